"""The house rules: which package may import which, what each may import from outside, a lazy root.

Imports are read from the source (every ``import``, at module level or inside a
function), so a lazy import that runs back up the layers fails here as surely
as a top-level one.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# Higher imports lower, never the other way; packages on one floor import each other never.
FLOORS = {
    "kinematics": 0,
    "maps": 1,
    "planner": 2,
    "render": 3,
    "vda5050": 3,
    "fleet": 4,
    "service": 5,
    "cli": 6,
}
# The root's leaf modules (the error tree and file parsing) are for everyone and import nobody.
SHARED = {"errors", "_parse"}


def _modules() -> list[tuple[str, Path]]:
    out = [(pkg, p) for pkg in FLOORS if pkg != "cli" for p in sorted((REPO / pkg).rglob("*.py"))]
    return [*out, ("cli", REPO / "trailerplan" / "cli.py")]


def _imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            if node.module == "trailerplan":
                names.update(f"trailerplan.{a.name}" for a in node.names)
    return names


def _ours(name: str) -> str | None:
    parts = name.split(".")
    if parts[0] != "trailerplan" or len(parts) == 1:
        return None
    return parts[1]


def test_imports_point_one_way():
    wrong = []
    for pkg, path in _modules():
        for name in _imports(path):
            target = _ours(name)
            # The root's own names (``__version__``) are for everyone too.
            if target is None or target in SHARED or target.startswith("__") or target == pkg:
                continue
            if target not in FLOORS or FLOORS[target] >= FLOORS[pkg]:
                wrong.append(f"{path.relative_to(REPO)} imports {name}")
    assert not wrong, "\n".join(sorted(wrong))


def test_the_leaf_modules_import_nothing_of_ours():
    for leaf in SHARED:
        path = REPO / "trailerplan" / f"{leaf}.py"
        ours = {n for n in _imports(path) if _ours(n) not in (None, *SHARED)}
        assert not ours, (leaf, ours)


@pytest.mark.parametrize(
    ("library", "allowed"),
    [
        ("fastapi", {"service", "cli"}),
        ("starlette", {"service"}),
        ("pydantic", {"service", "cli"}),
        ("pydantic_settings", {"service"}),
        ("uvicorn", {"cli"}),
        # The store's SQL layer, its migrations and its PostgreSQL driver.
        ("sqlalchemy", {"service"}),
        ("alembic", {"service"}),
        ("psycopg", {"service"}),
        ("matplotlib", {"render"}),
        ("paho", {"vda5050"}),
        # PIL draws in render and decodes map images in maps; nowhere else.
        ("PIL", {"render", "maps"}),
    ],
)
def test_heavy_libraries_stay_in_their_rooms(library, allowed):
    users = {pkg for pkg, path in _modules() if any(n.split(".")[0] == library for n in _imports(path))}
    assert users <= allowed, users - allowed


def _loaded_after(statement: str) -> set[str]:
    tops = "sorted({m.split('.')[0] for m in sys.modules})"
    code = f"import sys, json; {statement}; print(json.dumps({tops}))"
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    return set(json.loads(proc.stdout))


def test_importing_the_kinematics_loads_no_planner_libraries():
    loaded = _loaded_after("import trailerplan.kinematics.train")
    assert "numpy" in loaded  # the import did happen
    assert not loaded & {"ompl", "fcl", "numba", "shapely", "scipy", "fastapi", "matplotlib"}, loaded
    # The rollout's one compiled loop needs numba; the planner's libraries still stay out.
    loaded = _loaded_after("import trailerplan.kinematics.rollout, trailerplan.kinematics.analysis")
    assert not loaded & {"ompl", "fcl", "shapely", "fastapi", "matplotlib"}, loaded


def test_the_root_is_lazy_and_its_names_load_on_first_use():
    assert not _loaded_after("import trailerplan") & {"ompl", "fcl", "numba", "shapely", "numpy"}
    loaded = _loaded_after("import trailerplan; assert trailerplan.Plan.__name__ == 'Plan'")
    assert "ompl" in loaded
    proc = subprocess.run(
        [sys.executable, "-c", "import trailerplan; trailerplan.NoSuchThing"], capture_output=True, text=True
    )
    assert proc.returncode == 1 and "has no attribute 'NoSuchThing'" in proc.stderr


def test_every_public_name_of_the_root_resolves():
    import trailerplan

    for name in trailerplan.__all__:
        assert getattr(trailerplan, name) is not None, name
    assert set(trailerplan.__all__) <= set(dir(trailerplan))


def test_what_crosses_the_pool_is_typed():
    # The functions the pool, the batch runner and Dask run: no dict[str, Any] goes in or out.
    import dataclasses
    import typing

    from trailerplan.fleet.jobs import PlanJob, run_plan_job
    from trailerplan.service.work import geojson_upload_job, ros_upload_job

    for fn in (run_plan_job, geojson_upload_job, ros_upload_job):
        hints = typing.get_type_hints(fn)
        assert dataclasses.is_dataclass(hints.pop("return")), fn.__name__
        assert not [k for k, v in hints.items() if typing.get_origin(v) is dict or v is dict], fn.__name__
    assert typing.get_type_hints(run_plan_job)["job"] is PlanJob
    for value in (PlanJob, typing.get_type_hints(run_plan_job)["return"]):
        assert value.__dataclass_params__.frozen, value  # type: ignore[attr-defined]
