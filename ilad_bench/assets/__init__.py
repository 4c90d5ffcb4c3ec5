"""Object sets of ilad-bench: five categories (ILAD, Sec. 5.1), procedural instances, mesh
import, watertight processing, CoACD collision hulls and a content-addressed cache.

```python
from ilad_bench.assets import CATEGORIES, object_ids, load_objects
objs = load_objects("bottle", "train")          # builds missing objects on demand
objs[0].visual_mesh, objs[0].collision_meshes, objs[0].mass_kg, objs[0].surface_points(1024)
```
"""

from ilad_bench.assets.categories import CATEGORIES, SPLITS, category_spec
from ilad_bench.assets.store import ObjectAsset, build_many, build_object, load_objects, object_ids, recipes

__all__ = [
    "CATEGORIES",
    "SPLITS",
    "ObjectAsset",
    "build_many",
    "build_object",
    "category_spec",
    "load_objects",
    "object_ids",
    "recipes",
]
