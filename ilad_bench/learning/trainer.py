"""The shared training loop of the four methods: rollouts -> (joint learning) -> advantages ->
natural-gradient step on theta_p with optional demo terms -> baseline (and critic) fit.

The paper's Algorithm 1 is this loop with every option on (ILAD); the other methods switch parts
off (Sec. 4.1): RL uses the state only; RL+PC adds the PointNet and joint learning; DAPG+PC adds
BC pre-training and DAPG's demo term; ILAD replaces that term by Eq. 1's second and third terms.
A method supplies a `TrainerSpec`; the method-specific maths (the demo weights) stay in its file.

Policy inputs and exploration (docs/differences.md, "Policy inputs and exploration"): the policy's
state input is normalized (`PolicyConfig.obs_norm`: by the demos' statistics, frozen, as mjrl's BC
sets them, or by running statistics of the rollouts), methods that pre-train on demos start from
the demo actions' per-dimension std (`init_log_std_from_demos`), and the log std never goes below
`min_log_std` (mjrl's floor).

Resuming: a checkpoint holds every network, optimizer and normalizer; all randomness of iteration
k is derived from (ctx.seed, k) (see `rollout.py`); and the env is restarted after every
checkpoint, because a PhysX scene is not history-independent across seeded resets (measured: the
same actions diverge after ~65 steps in a scene that ran earlier episodes). So a killed job resumed
from `ctx.checkpoints.latest()` ends with exactly the parameters of an uninterrupted one.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Callable

import torch

from ilad_bench.api import MethodContext
from ilad_bench.demos.defaults import PAPER_NUM_DEMOS
from ilad_bench.errors import IladBenchError, check_number
from ilad_bench.learning.bc import BCConfig, bc_pretrain, check_bc_config, joint_learning_update
from ilad_bench.learning.demos import DemoBatch, prepare_demos
from ilad_bench.learning.gae import discounted_returns, gae_advantages
from ilad_bench.learning.networks import GaussianPolicy, PointNetEncoder, ValueBaseline, gaussian_kl, gaussian_log_prob
from ilad_bench.learning.npg import NPGConfig, check_npg_config, npg_step
from ilad_bench.learning.rollout import collect_rollouts, derive_seeds, torch_generator

#: 2: the policy's state normalizer (obs_norm.*) is in its state_dict.
CHECKPOINT_FORMAT = 2
#: Values of PolicyConfig.obs_norm.
OBS_NORMS = ("auto", "demos", "running", "none")


@dataclasses.dataclass
class PolicyConfig:
    """Gaussian MLP policy (supplementary Tab. of hyper-parameters)."""

    policy_hidden: tuple[int, ...] = (32, 32)
    """Hidden widths of the decision-making MLP theta_p (tanh)."""
    init_log_std: float = 0.0
    """Initial state-independent log standard deviation (every dimension; see init_log_std_from_demos)."""
    obs_norm: str = "auto"
    """Normalization of the policy's state input: "demos" (mean / std of the demo states, frozen;
    mjrl's BC), "running" (running mean / std of every iteration's rollouts, updated before the
    policy step; started from the demos when the method has them), "none" (the raw state),
    "auto" ("demos" for methods with demos, else "running"). Clipped to +-10, std floored at 0.01."""
    init_log_std_from_demos: bool = True
    """Methods that pre-train on demos start from log_std[d] = log std of the demo actions in
    dimension d (mjrl's BC set_variance_with_data) instead of init_log_std."""
    min_log_std: float = -3.0
    """Floor of the log std, kept after every policy step (mjrl's min_log_std; the authors' code: -3.0)."""


@dataclasses.dataclass
class PointNetConfig:
    """PointNet encoder theta_pc for obs["object_pointcloud"]."""

    pointnet_widths: tuple[int, ...] = (1024, 512, 32)
    """PointNet per-point widths; the last is the embedding size. Paper: (1024, 512, 32); authors' code: (16, 32, 32)."""
    pointnet_batch_norm: bool = True
    """Batch norm after each PointNet per-point layer (authors' code)."""


@dataclasses.dataclass
class BaselineConfig:
    """Value baseline V(s) (and ILAD's critic Q(s, a)): MLP on normalized state + time features."""

    baseline_hidden: tuple[int, ...] = (128, 128)
    """Hidden widths of V (and Q) (ReLU)."""
    baseline_lr: float = 1e-3
    """Adam learning rate of V (and Q)."""
    baseline_epochs: int = 2
    """Epochs of V (and Q) over each iteration's rollouts."""
    baseline_batch_size: int = 64
    """Mini-batch size of the V (and Q) fit."""


# Method configs are flat (profiles set `method.<name>.<field>`): they inherit the fields of the
# per-part configs above, and the core functions take the method config as that part's config.
@dataclasses.dataclass
class PGConfig(BaselineConfig, NPGConfig, PolicyConfig):
    """Options every method shares: the rollout budget, the policy and the NPG/TRPO core."""

    iterations: int = 1500
    """Training iterations (authors' code: 1500)."""
    trajectories_per_iter: int = 200
    """Episodes collected per iteration (paper: 200)."""
    num_envs: int = 10
    """Parallel environments per rollout round (the task's vector env)."""
    checkpoint_every: int = 10
    """Save a checkpoint every this many iterations (and at the end)."""

    def validate(self) -> None:
        """Raise IladBenchError (`field=value: what is allowed`) for a value training cannot use.
        The one place of these rules: the Trainer calls it, and the harness calls it for every job
        of a run before any work starts (`harness.job.build_config`). Subclasses extend it."""
        check_policy_config(self)
        check_npg_config(self)
        check_baseline_config(self)
        for name in ("iterations", "trajectories_per_iter", "num_envs", "checkpoint_every"):
            check_number(name, getattr(self, name), integer=True, ge=1)


@dataclasses.dataclass
class PointCloudPGConfig(BCConfig, PointNetConfig, PGConfig):
    """PGConfig plus the PointNet encoder and its behaviour-cloning options (RL+PC, DAPG+PC, ILAD)."""

    def validate(self) -> None:
        """PGConfig's rules plus the PointNet's and behaviour cloning's."""
        super().validate()
        check_widths("pointnet_widths", self.pointnet_widths, nonempty=True)
        check_bc_config(self)


@dataclasses.dataclass
class DemoPGConfig(PointCloudPGConfig):
    """PointCloudPGConfig plus the demonstrations and DAPG's demo weight lambda0 * lambda1^k."""

    num_demos: int = PAPER_NUM_DEMOS
    """Demo trajectories used (paper: 100; 1000 = "large"); the first N of the dataset, 0 = all.
    The harness sets it from the profile's demos.num (`--demos N`)."""
    lambda0: float = 0.1
    """lambda0 of the demo weight lambda0 * lambda1^k (paper supplementary: 0.1)."""
    lambda1: float = 0.99
    """lambda1 of the demo weight lambda0 * lambda1^k (paper supplementary: 0.99)."""

    def validate(self) -> None:
        """PointCloudPGConfig's rules plus the demo count's."""
        super().validate()
        check_number("num_demos", self.num_demos, integer=True, ge=0)


@dataclasses.dataclass
class DemoTermInputs:
    """What a method's demo-weight function sees each iteration (all on the demo samples)."""

    iteration: int
    """k, the policy-update iteration."""
    log_prob: torch.Tensor
    """log pi_theta(a | s) of each demo pair under the current policy (M,)."""
    traj_index: torch.Tensor
    """Demo trajectory of each pair (M,), in [0, num_trajectories)."""
    num_trajectories: int
    advantage: torch.Tensor | None
    """A_phi(s, a) = Q(s, a) - V(s), divided by the rollout advantages' std (M,); None unless the
    spec fits a critic."""


@dataclasses.dataclass
class TrainerSpec:
    """How a method uses the shared loop."""

    method: str
    use_pointcloud: bool = False
    """Policy input [state, PointNet(points)] instead of the state alone (the config is then a
    PointCloudPGConfig)."""
    joint_learning_interval: int = 0
    """Update theta_pc by Eq. 2 on the rollouts when k % T == 0; 0 never."""
    pretrain: bool = False
    """BC pre-training of the whole policy on the demos before iteration 0."""
    needs_demos: bool = False
    """Load the demos (ctx.load_demos) for pre-training and/or the demo term."""
    num_demos: int = 0
    """Use the first `num_demos` demo trajectories; 0 all of them."""
    demo_weights: Callable[[DemoTermInputs], torch.Tensor] | None = None
    """Per-demo-pair weight of grad log pi in the augmented gradient; None: no demo term."""
    fit_critic: bool = False
    """Fit Q(s, a) on rollout returns alongside V(s) (ILAD's A_phi)."""


class PolicyAgent:
    """`ilad_bench.api.Agent` over a `GaussianPolicy`: the mean (deterministic) or a sample, in [-1, 1]."""

    def __init__(self, policy: GaussianPolicy, device: str = "cpu", seed: int = 0) -> None:
        self.policy = policy
        self.device = device
        self._gen = torch_generator(seed, 104729)

    @torch.no_grad()
    def act(self, obs: dict[str, Any], deterministic: bool = True) -> torch.Tensor:
        """Batched action for batched observations."""
        self.policy.eval()
        keys = ("state", "object_pointcloud") if self.policy.encoder is not None else ("state",)
        o = {k: torch.as_tensor(obs[k]).to(self.device, torch.float32) for k in keys}
        mean = self.policy(o)
        if not deterministic:
            noise = torch.randn(mean.shape, generator=self._gen).to(self.device)
            mean = mean + torch.exp(self.policy.log_std) * noise
        return mean.clamp(-1.0, 1.0)


def check_widths(name: str, widths: Any, nonempty: bool = False) -> None:
    """Raise IladBenchError unless `widths` is a list of layer widths (integers >= 1)."""
    ok = isinstance(widths, (tuple, list)) and (bool(widths) or not nonempty)
    if not ok or not all(isinstance(w, int) and not isinstance(w, bool) and w >= 1 for w in widths):
        raise IladBenchError(f"{name}={widths!r}: must be a list of integers >= 1" + (" (at least one)" if nonempty else ""))


def check_baseline_config(cfg: BaselineConfig) -> None:
    """Raise IladBenchError for BaselineConfig values the V (and Q) fit cannot use."""
    check_widths("baseline_hidden", cfg.baseline_hidden)
    check_number("baseline_lr", cfg.baseline_lr, gt=0)
    check_number("baseline_epochs", cfg.baseline_epochs, integer=True, ge=0)
    check_number("baseline_batch_size", cfg.baseline_batch_size, integer=True, ge=1)


def check_policy_config(cfg: PolicyConfig) -> None:
    """Raise IladBenchError for PolicyConfig values the policy cannot use."""
    check_widths("policy_hidden", cfg.policy_hidden)
    check_number("init_log_std", cfg.init_log_std)
    if cfg.obs_norm not in OBS_NORMS:
        raise IladBenchError(f"obs_norm={cfg.obs_norm!r} is not one of {', '.join(OBS_NORMS)}")
    if not math.isfinite(cfg.min_log_std):
        raise IladBenchError(f"min_log_std={cfg.min_log_std} must be a finite number (e.g. -3.0, the authors' floor)")
    if cfg.init_log_std < cfg.min_log_std:
        raise IladBenchError(f"init_log_std={cfg.init_log_std} is below min_log_std={cfg.min_log_std}; raise init_log_std or lower min_log_std")


def resolve_obs_norm(cfg: PolicyConfig, method: str, has_demos: bool) -> str:
    """The normalization a job uses: obs_norm with "auto" resolved ("demos" with demos, else "running")."""
    check_policy_config(cfg)
    if cfg.obs_norm == "auto":
        return "demos" if has_demos else "running"
    if cfg.obs_norm == "demos" and not has_demos:
        raise IladBenchError(f"obs_norm='demos' needs demonstrations, and method {method} uses none; use 'running' or 'none'")
    return cfg.obs_norm


def build_policy(
    state_dim: int, action_dim: int, policy_cfg: PolicyConfig, pointnet_cfg: PointNetConfig | None, init_seed: int
) -> GaussianPolicy:
    """Create the policy with parameters drawn from a generator seeded by `init_seed` only (its
    state normalizer starts empty, i.e. as the identity)."""
    check_policy_config(policy_cfg)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(init_seed)
        enc = PointNetEncoder(pointnet_cfg.pointnet_widths, pointnet_cfg.pointnet_batch_norm) if pointnet_cfg is not None else None
        policy = GaussianPolicy(state_dim, action_dim, policy_cfg.policy_hidden, policy_cfg.init_log_std, enc, policy_cfg.min_log_std)
    return policy.eval()


def policy_from_state(state: dict[str, Any], device: str = "cpu") -> GaussianPolicy:
    """Rebuild the policy stored in a checkpoint `state` (see `Trainer.state`)."""
    if state.get("format") != CHECKPOINT_FORMAT:
        raise IladBenchError(f"checkpoint format {state.get('format')!r} is not {CHECKPOINT_FORMAT}; retrain or use the matching ilad-bench version")
    pc = PointNetConfig(**state["pointnet_cfg"]) if state["pointnet_cfg"] is not None else None
    policy = build_policy(state["state_dim"], state["action_dim"], PolicyConfig(**state["policy_cfg"]), pc, 0)
    policy.load_state_dict(state["policy"])
    return policy.to(device).eval()


def part_config(part: type, cfg: Any) -> dict[str, Any]:
    """The fields of the per-part config `part` (e.g. PolicyConfig) read from a method config."""
    return {f.name: getattr(cfg, f.name) for f in dataclasses.fields(part)}


def _chunked(fn: Callable[[dict[str, torch.Tensor]], torch.Tensor], obs: dict[str, torch.Tensor]) -> torch.Tensor:
    """fn over `obs` in chunks of about 2^17 points (PointNet activations stay bounded)."""
    n = obs["state"].shape[0]
    pc = obs.get("object_pointcloud")
    chunk = max(1, 2**17 // pc.shape[1]) if pc is not None else 65536
    return torch.cat([fn({k: v[i : i + chunk] for k, v in obs.items()}) for i in range(0, max(n, 1), chunk)], 0)


def fit_regression(
    model: ValueBaseline,
    opt: torch.optim.Optimizer,
    inputs: tuple[torch.Tensor, ...],
    targets: torch.Tensor,
    cfg: BaselineConfig,
    generator: torch.Generator,
) -> float:
    """Fit `model(*inputs) ~ targets` by MSE with Adam mini-batches; returns the final epoch's loss."""
    n = targets.shape[0]
    last = float("nan")
    for _ in range(cfg.baseline_epochs):
        perm = torch.randperm(n, generator=generator).to(targets.device)
        total = 0.0
        for s in range(0, n, cfg.baseline_batch_size):
            idx = perm[s : s + cfg.baseline_batch_size]
            loss = ((model(*(x[idx] for x in inputs)) - targets[idx]) ** 2).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += float(loss.detach()) * idx.numel()
        last = total / max(n, 1)
    return last


class Trainer:
    """One (method, config, ctx) training job over the shared loop (see the module docstring)."""

    def __init__(self, cfg: PGConfig, spec: TrainerSpec, ctx: MethodContext) -> None:
        if spec.use_pointcloud and not isinstance(cfg, PointCloudPGConfig):
            raise IladBenchError(f"method {spec.method}: use_pointcloud needs a PointCloudPGConfig")
        if (spec.pretrain or spec.demo_weights is not None) and ctx.load_demos is None:
            raise IladBenchError(f"method {spec.method} needs demonstrations but the context has no load_demos; the harness must provide it when needs_demos(cfg) is true")
        cfg.validate()
        self.obs_norm = resolve_obs_norm(cfg, spec.method, spec.needs_demos)
        self.cfg, self.spec, self.ctx = cfg, spec, ctx
        self.device = ctx.device
        self.obs_keys = ("state", "object_pointcloud") if spec.use_pointcloud else ("state",)

    # -- state -----------------------------------------------------------------------------------
    def _build(self, state_dim: int, action_dim: int, horizon: int) -> None:
        cfg, spec = self.cfg, self.spec
        self.state_dim, self.action_dim, self.horizon = state_dim, action_dim, horizon
        init = derive_seeds(self.ctx.seed, 1, n=3)
        self.policy = build_policy(state_dim, action_dim, cfg, cfg if spec.use_pointcloud else None, init[0]).to(self.device)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(init[1])
            self.value = ValueBaseline(state_dim, horizon, cfg.baseline_hidden).to(self.device)
            torch.manual_seed(init[2])
            self.critic = ValueBaseline(state_dim, horizon, cfg.baseline_hidden, action_dim=action_dim).to(self.device) if spec.fit_critic else None
        self.value_opt = torch.optim.Adam(self.value.parameters(), lr=cfg.baseline_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.baseline_lr) if self.critic is not None else None

    def state(self, iteration: int) -> dict[str, Any]:
        """Everything needed to resume after `iteration` completed iterations (and to act)."""
        return {
            "format": CHECKPOINT_FORMAT,
            "method": self.spec.method,
            "iteration": iteration,
            "state_dim": self.state_dim,
            "action_dim": self.action_dim,
            "horizon": self.horizon,
            "policy_cfg": part_config(PolicyConfig, self.cfg),
            "pointnet_cfg": part_config(PointNetConfig, self.cfg) if self.spec.use_pointcloud else None,
            "obs_norm": self.obs_norm,
            "policy": self.policy.state_dict(),
            "value": self.value.state_dict(),
            "value_opt": self.value_opt.state_dict(),
            "critic": self.critic.state_dict() if self.critic is not None else None,
            "critic_opt": self.critic_opt.state_dict() if self.critic_opt is not None else None,
        }

    def _load(self, state: dict[str, Any]) -> None:
        if state.get("format") != CHECKPOINT_FORMAT or state.get("method") != self.spec.method:
            raise IladBenchError(
                f"checkpoint in {self.ctx.run_dir} (method {state.get('method')!r}, format {state.get('format')!r}) is not a "
                f"{self.spec.method} checkpoint of format {CHECKPOINT_FORMAT}; use a fresh run folder"
            )
        if (state["state_dim"], state["action_dim"]) != (self.state_dim, self.action_dim):
            raise IladBenchError(f"checkpoint dims {state['state_dim']}/{state['action_dim']} do not match the task's {self.state_dim}/{self.action_dim}; use a fresh run folder")
        self.policy.load_state_dict(state["policy"])
        self.value.load_state_dict(state["value"])
        self.value_opt.load_state_dict(state["value_opt"])
        if self.critic is not None:
            self.critic.load_state_dict(state["critic"])
            self.critic_opt.load_state_dict(state["critic_opt"])
        self.policy.eval()

    # -- the loop --------------------------------------------------------------------------------
    def run(self) -> None:
        """Train to `cfg.iterations`, resuming from the latest checkpoint when there is one."""
        cfg, spec, ctx = self.cfg, self.spec, self.ctx
        env = self._fresh_env()
        try:
            obs = self._probe_obs
            self._build(int(torch.as_tensor(obs["state"]).shape[-1]), int(env.single_action_dim), int(env.max_episode_steps))
            self.demos: DemoBatch | None = None
            if spec.needs_demos:
                self.demos = prepare_demos(ctx.load_demos(), spec.num_demos, self.state_dim, self.action_dim, self.obs_keys, self.device)  # type: ignore[misc]
            latest = ctx.checkpoints.latest()
            if latest is not None:
                self._load(latest[1])
                start = int(latest[1]["iteration"])
            else:
                start = 0
                if self.demos is not None and self.obs_norm != "none":
                    # mjrl's BC: the policy's input shift / scale from the demo states, before cloning
                    self.policy.obs_norm.fit(self.demos.obs["state"])
                if spec.pretrain:
                    assert self.demos is not None
                    loss = bc_pretrain(self.policy, self.demos.obs, self.demos.actions, cfg, torch_generator(ctx.seed, 3))  # type: ignore[arg-type]
                    if cfg.init_log_std_from_demos:
                        self.policy.set_log_std_from_actions_(self.demos.actions)
                    ctx.logger.info(
                        f"{spec.method}: BC pre-training on {len(self.demos)} demo pairs, final loss {loss:.4f}; "
                        f"state normalization {self.obs_norm}, initial log std mean {float(self.policy.log_std.detach().mean()):.3f}"
                    )
                    ctx.checkpoints.save(0, self.state(0))
            agent = PolicyAgent(self.policy, self.device, ctx.seed)
            for k in range(start, cfg.iterations):
                metrics = self.iteration(env, k)
                ctx.report(k, metrics, agent)
                if (k + 1) % cfg.checkpoint_every == 0 or k + 1 == cfg.iterations:
                    ctx.checkpoints.save(k + 1, self.state(k + 1))
                    if k + 1 < cfg.iterations:
                        # A physics scene is not history-independent across resets (PhysX contact
                        # caches): restart the env at each checkpoint, as a resumed run does.
                        env.close()
                        env = self._fresh_env()
        finally:
            env.close()

    def _fresh_env(self):
        """A new train-split VecEnv, reset once with seeds derived from the job's seed."""
        env = self.ctx.task.make(self.cfg.num_envs, split="train", seed=self.ctx.seed)
        self._probe_obs, _ = env.reset(seed=derive_seeds(self.ctx.seed, 2, n=int(env.num_envs)))
        return env

    def _features(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        with torch.no_grad():
            self.policy.eval()
            return _chunked(self.policy.features, obs)

    def iteration(self, env, k: int) -> dict[str, float]:
        """One iteration k of Algorithm 1; returns its metrics."""
        cfg, spec, ctx = self.cfg, self.spec, self.ctx
        t0 = time.perf_counter()
        batch = collect_rollouts(env, self.policy, cfg.trajectories_per_iter, seed=ctx.seed, iteration=k, device=self.device, obs_keys=self.obs_keys)
        t_rollout = time.perf_counter() - t0
        gen = torch_generator(ctx.seed, k, 5)
        obs = batch.flat_obs()
        acts = batch.flat(batch.actions)
        metrics: dict[str, float] = {}
        if self.obs_norm == "running":
            # Before anything learns from this batch: every log-prob of this iteration (old and
            # new, rollouts and demos) and the joint-learning update see the same normalization.
            self.policy.obs_norm.update(obs["state"])
        # Alg. 1 lines 5-6: every T iterations, theta_pc by Eq. 2 on the fresh rollouts.
        if spec.use_pointcloud and spec.joint_learning_interval > 0 and k % spec.joint_learning_interval == 0:
            metrics["bc_joint_loss"] = joint_learning_update(self.policy, obs, acts, cfg, gen)  # type: ignore[arg-type]
        # Advantages A^{pi_theta} by GAE with the current baseline; standardized (DAPG's code).
        state_bt, t_bt = batch.obs["state"], batch.timesteps()
        with torch.no_grad():
            v_bt = self.value(state_bt.reshape(-1, self.state_dim), t_bt.reshape(-1)).reshape(batch.valid.shape)
        adv_bt = gae_advantages(batch.rewards, v_bt, batch.valid, batch.terminated, cfg.gamma, cfg.gae_lambda)
        ret_bt = discounted_returns(batch.rewards, batch.valid, cfg.gamma)
        adv = batch.flat(adv_bt)
        adv_std = adv.std() if adv.numel() > 1 else torch.ones(())
        adv_std = torch.clamp(adv_std, min=1e-8)
        adv = (adv - adv.mean()) / adv_std
        # Policy-gradient step on theta_p (Eq. 1 or plain PG): the PointNet is frozen here.
        feats = self._features(obs)
        log_std = self.policy.log_std
        with torch.no_grad():
            mean_old = self.policy.mean_from_features(feats)
            logp_old = gaussian_log_prob(acts, mean_old, log_std)
            log_std_old = log_std.detach().clone()
        demo_w = None
        if self.demos is not None and spec.demo_weights is not None:
            d = self.demos
            dfeats = self._features(d.obs)
            with torch.no_grad():
                d_logp_old = gaussian_log_prob(d.actions, self.policy.mean_from_features(dfeats), log_std)
                a_phi = None
                if self.critic is not None:
                    a_phi = (self.critic(d.obs["state"], d.t, d.actions) - self.value(d.obs["state"], d.t)) / adv_std
                demo_w = spec.demo_weights(DemoTermInputs(k, d_logp_old, d.traj_index, d.num_trajectories, a_phi)).detach()
            metrics["demo_weight_mean"] = float(demo_w.mean())
            if a_phi is not None:
                # ILAD's learned demo advantage (in rollout-advantage std units): its spread
                # against its mean says how much of the third term of Eq. 1 is signal.
                metrics.update(demo_advantage_mean=float(a_phi.mean()), demo_advantage_std=float(a_phi.std()),
                               demo_advantage_negative=float((a_phi < 0).float().mean()))
        n_total = adv.numel() + (demo_w.numel() if demo_w is not None else 0)

        def surrogate() -> torch.Tensor:
            logp = gaussian_log_prob(acts, self.policy.mean_from_features(feats), self.policy.log_std)
            s = (torch.exp(logp - logp_old) * adv).sum()
            if demo_w is not None:
                dl = gaussian_log_prob(self.demos.actions, self.policy.mean_from_features(dfeats), self.policy.log_std)
                s = s + (torch.exp(dl - d_logp_old) * demo_w).sum()
            return s / n_total

        def kl() -> torch.Tensor:
            return gaussian_kl(mean_old, log_std_old, self.policy.mean_from_features(feats), self.policy.log_std).mean()

        metrics.update(npg_step(self.policy.policy_parameters(), surrogate, kl, cfg, project=self.policy.clamp_log_std_))
        # Baseline (and critic) fit on the rollout returns (after the step, as mjrl does).
        s_flat, t_flat, r_flat = batch.flat(state_bt), batch.flat(t_bt), batch.flat(ret_bt)
        self.value.norm.update(s_flat)
        metrics["value_loss"] = fit_regression(self.value, self.value_opt, (s_flat, t_flat), r_flat, cfg, gen)
        if self.critic is not None:
            self.critic.norm.update(s_flat)
            metrics["critic_loss"] = fit_regression(self.critic, self.critic_opt, (s_flat, t_flat, acts), r_flat, cfg, gen)  # type: ignore[arg-type]
        t_learn = time.perf_counter() - t0 - t_rollout
        ep_ret = (batch.rewards * batch.valid).sum(1)
        metrics.update(
            return_mean=float(ep_ret.mean()),
            success_rate=float(batch.success.float().mean()),
            episode_length=float(batch.valid.sum(1).float().mean()),
            env_steps=float(batch.num_steps),
            log_std_mean=float(self.policy.log_std.detach().mean()),
            log_std_min=float(self.policy.log_std.detach().min()),
            time_sim_s=batch.env_time_s,
            time_policy_s=t_rollout - batch.env_time_s,
            time_learn_s=t_learn,
        )
        return metrics


def load_policy_agent(cfg: Any, state: dict[str, Any], ctx: MethodContext) -> PolicyAgent:
    """`MethodSpec.load_agent` shared by the built-in methods: the checkpoint's policy as an Agent."""
    return PolicyAgent(policy_from_state(state, ctx.device), ctx.device, ctx.seed)
