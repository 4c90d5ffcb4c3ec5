"""ilad_bench.io, ilad_bench.errors and the git record of provenance."""

from __future__ import annotations

import json
import stat

import pytest

from ilad_bench import io
from ilad_bench.errors import plural, unknown_choice


def test_atomic_write_json_replaces_whole_file(tmp_path) -> None:
    p = tmp_path / "sub" / "r.json"
    io.atomic_write_json(p, {"b": 1, "a": [1, 2]})
    assert json.loads(p.read_text()) == {"a": [1, 2], "b": 1}
    assert stat.S_IMODE(p.stat().st_mode) == 0o644
    assert [f.name for f in p.parent.iterdir()] == ["r.json"]  # no temporary left behind


def test_atomic_path_leaves_nothing_on_failure(tmp_path) -> None:
    p = tmp_path / "x.bin"
    p.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with io.atomic_path(p) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("killed")
    assert p.read_bytes() == b"old"
    assert sorted(f.name for f in tmp_path.iterdir()) == ["x.bin"]


def test_hash_json_is_key_order_independent() -> None:
    assert io.hash_json({"a": 1, "b": 2}) == io.hash_json({"b": 2, "a": 1})
    assert io.hash_json({"a": 1}) != io.hash_json({"a": 2})


def test_unknown_choice_lists_known_with_plural() -> None:
    err = unknown_choice("category", "chair", ["mug", "can"])
    assert str(err) == "unknown category 'chair'; known categories: can, mug"
    assert plural("method") == "methods" and plural("key") == "keys"


def test_atomic_write_video_keeps_format_and_leaves_no_temporary(tmp_path) -> None:
    import imageio.v2 as imageio
    import numpy as np

    frames = [np.full((16, 16, 3), 40 * i, dtype=np.uint8) for i in range(5)]
    out = tmp_path / "clip.mp4"
    io.atomic_write_video(out, frames, fps=10)
    assert len(imageio.mimread(out)) == 5
    assert [f.name for f in tmp_path.iterdir()] == ["clip.mp4"]


def test_without_new_defaults_drops_only_keys_at_their_default() -> None:
    from ilad_bench.io import without_new_defaults

    obj = {"a": 1, "b": "best", "cem": {"execute": "best", "n": 3}, "demos": {"execute": "mean"}}
    out = without_new_defaults(obj, {"b": "best", "cem": {"execute": "best"}, "demos": {"execute": "best"}, "missing": 0})
    assert out == {"a": 1, "cem": {"n": 3}, "demos": {"execute": "mean"}}  # a changed setting stays hashed
    assert obj["cem"] == {"execute": "best", "n": 3} and obj["b"] == "best"  # the input is left as it was


def test_git_revision_names_the_uncommitted_paths(tmp_path) -> None:
    import subprocess

    from ilad_bench.harness import provenance

    repo = tmp_path / "repo"
    repo.mkdir()
    git = lambda *a: subprocess.run(["git", "-C", str(repo), *a], check=True, capture_output=True)  # noqa: E731
    git("init", "-q")
    (repo / "code.py").write_text("x = 1\n")
    git("add", "code.py")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "c")
    clean = provenance.git_revision(repo)
    assert len(clean["revision"]) == 40 and clean["dirty"] is False
    assert clean["dirty_paths"] == [] and clean["dirty_count"] == 0
    (repo / "code.py").write_text("x = 2\n")
    (repo / "results").mkdir()
    (repo / "results" / "new.json").write_text("{}")
    dirty = provenance.git_revision(repo)
    assert dirty["revision"] == clean["revision"] and dirty["dirty"] is True
    assert sorted(dirty["dirty_paths"]) == ["code.py", "results/"] and dirty["dirty_count"] == 2
    # not a checkout: everything unknown, never a guess
    (tmp_path / "plain").mkdir()
    assert provenance.git_revision(tmp_path / "plain") == {"revision": None, "dirty": None, "dirty_paths": None,
                                                           "dirty_count": None}


def test_code_hash_follows_the_python_source_on_disk_and_nothing_else(tmp_path) -> None:
    import subprocess

    from ilad_bench.harness import provenance

    repo = tmp_path / "repo"
    repo.mkdir()
    git = lambda *a: subprocess.run(["git", "-C", str(repo), *a], check=True, capture_output=True)  # noqa: E731
    git("init", "-q")
    (repo / "pkg").mkdir()
    (repo / "pkg" / "code.py").write_text("x = 1\n")
    (repo / "notes.json").write_text("{}")
    (repo / ".gitignore").write_text("runs/\n")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "c")
    first = provenance.code_sha256(repo)
    assert len(first) == 64 and provenance.git_revision(repo)["code_sha256"] == first
    # not code, ignored, or a commit of the same content: the same hash
    (repo / "notes.json").write_text('{"a": 1}')
    (repo / "runs").mkdir()
    (repo / "runs" / "scratch.py").write_text("y = 0\n")
    git("add", "notes.json")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "d")
    assert provenance.code_sha256(repo) == first
    # an edit, an untracked module, a deleted module: each a new hash
    (repo / "pkg" / "code.py").write_text("x = 2\n")
    edited = provenance.code_sha256(repo)
    (repo / "pkg" / "new.py").write_text("")
    added = provenance.code_sha256(repo)
    (repo / "pkg" / "new.py").unlink()
    assert provenance.code_sha256(repo) == edited
    (repo / "pkg" / "code.py").unlink()
    assert len({first, edited, added, provenance.code_sha256(repo)}) == 4
    (tmp_path / "plain").mkdir()
    assert provenance.code_sha256(tmp_path / "plain") is None


def test_an_attempt_whose_code_changed_while_it_ran_is_recorded_and_marked() -> None:
    from ilad_bench.harness import provenance

    def git(rev: str, code: str | None) -> dict:
        return {"revision": rev * 40, "dirty": True, "code_sha256": code}

    started = provenance.with_attempts({"git": git("a", "1"), "versions": {}, "machine": {}}, None, None)
    assert provenance.note_code_change(started, git("a", "1")) is None  # same code: nothing to add
    assert provenance.note_code_change(started, git("a", None)) is None  # unknown at the end: no claim
    edited = provenance.note_code_change(started, git("a", "2"))
    assert edited["attempts"][0]["git_at_end"] == git("a", "2") and edited["git"] == started["git"]
    assert "git_at_end" not in started["attempts"][0]  # the input is left as it was
    assert provenance.revisions(edited) == ["a" * 10 + "+dirty", "a" * 10 + "+dirty" + provenance.EDITED_MARK]
    resumed = provenance.with_attempts({"git": git("b", "3"), "versions": {}, "machine": {}}, edited, 50)
    assert provenance.note_code_change(resumed, git("b", "3")) is None  # the resume's own start counts
    assert provenance.revisions(resumed) == ["a" * 10 + "+dirty", "a" * 10 + "+dirty+edited-mid-run", "b" * 10 + "+dirty"]
    with pytest.raises(ValueError, match="attempts"):
        provenance.note_code_change({"git": git("a", "1")}, git("a", "2"))


def test_attempts_keep_each_resume_and_revisions_list_them_in_order() -> None:
    from ilad_bench.harness import provenance

    def prov(rev: str, dirty: bool = False) -> dict:
        return {"git": {"revision": rev * 40, "dirty": dirty}, "versions": {"torch": "2"}, "machine": {"host": "h"}, "demos": None}

    first = provenance.with_attempts(prov("a"), None, None)  # a fresh start
    assert [a["from_iteration"] for a in first["attempts"]] == [0]
    assert first["attempts"][0]["git"] == first["git"] and "demos" not in first["attempts"][0]
    second = provenance.with_attempts(prov("b", dirty=True), first, 75)  # resumed at 75 by other code
    assert [(a["from_iteration"], a["git"]["revision"][0]) for a in second["attempts"]] == [(0, "a"), (75, "b")]
    assert second["git"]["revision"] == "b" * 40  # the top level: the attempt that evaluated it
    assert provenance.revisions(second) == ["a" * 10, "b" * 10 + "+dirty"]
    third = provenance.with_attempts(prov("a"), second, 150)
    assert provenance.revisions(third) == ["a" * 10, "b" * 10 + "+dirty"]  # no repeats, first-seen order
    # a folder from before attempts were recorded: its one record becomes an attempt of unknown start
    old = provenance.with_attempts(prov("b"), prov("a"), 25)
    assert [(a["from_iteration"], a["git"]["revision"][0]) for a in old["attempts"]] == [(None, "a"), (25, "b")]
    # an unreadable earlier record is said, not invented; a restart from scratch forgets the folder's past
    lost = provenance.with_attempts(prov("b"), None, 25)
    assert lost["attempts"][0] == {"from_iteration": None, "unreadable": True}
    assert len(provenance.with_attempts(prov("b"), second, None)["attempts"]) == 1
    assert provenance.revisions(prov("c")) == ["c" * 10]  # an entry without attempts (before session 33)
