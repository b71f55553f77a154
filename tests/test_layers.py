"""The house: every import in ``nidtools/`` and ``cli/`` runs down the layers below
(or within its own package), and no module imports itself back through others.

Layers, bottom first (the README draws them):

0. utilities: errors, paths, atomic, geometry, threads, memory, progress, timing, prefetch,
   imageio, association, registry (and the package root, which holds the version);
1. conventions: config, camera, trajectory;
2. artifacts (the versioned files between stages);
3. sources: datasets, synth;
4. preprocess;
5. slam;
6. after slam: mesh, evaluate, export;
7. presentation: viz, info, demo;
8. cli (the commands).

Within slam, its rooms, bottom first: alignment, graph, mapping, tracking, the state a
checkpoint carries, the system that ties them, then run (a ``nid slam`` call's files); the
package root re-exports ``run_slam``.

Function-level (lazy) imports count too: they are arrows all the same.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

LAYERS: list[set[str]] = [
    {
        "nidtools",
        "errors",
        "registry",
        "atomic",
        "jit",
        "geometry",
        "threads",
        "memory",
        "progress",
        "timing",
        "prefetch",
        "imageio",
        "association",
        "paths",
    },
    {"config", "camera", "trajectory"},
    {"artifacts"},
    {"datasets", "synth"},
    {"preprocess"},
    {"slam"},
    {"mesh", "evaluate", "export"},
    {"viz", "info", "demo"},
    {"cli"},
]


SLAM_ROOMS = ["alignment", "graph", "mapping", "tracking", "state", "system", "run"]


def _slam_room(module: str) -> int | None:
    """The rank of a ``nidtools.slam`` module's room (None outside slam)."""
    parts = module.split(".")
    if parts[:2] != ["nidtools", "slam"]:
        return None
    if len(parts) == 2:  # the package root: the lazy run_slam
        return len(SLAM_ROOMS)
    if parts[2] not in SLAM_ROOMS:
        raise AssertionError(f"{module} is in no room of slam: add it to SLAM_ROOMS")
    return SLAM_ROOMS.index(parts[2])


def _upward_in_slam(graph: dict[str, set[str]]) -> list[str]:
    return sorted(
        f"{src} -> {dst}"
        for src, dsts in graph.items()
        for dst in dsts
        if (a := _slam_room(src)) is not None and (b := _slam_room(dst)) is not None and b > a
    )


def _modules() -> dict[str, Path]:
    out = {}
    for top in ("nidtools", "cli"):
        for path in (ROOT / top).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = path
    return out


def _imports(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the project modules it imports (anywhere in its body)."""

    def resolve(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = defaultdict(set)
    for name, path in modules.items():
        for node in ast.walk(ast.parse(path.read_text())):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                # ``from pkg import sub`` imports the submodule when there is one.
                targets = [f"{node.module}.{a.name}" for a in node.names]
            for target in targets:
                found = resolve(target)
                if found is not None and found != name:
                    graph[name].add(found)
    return graph


def _package(module: str) -> str:
    parts = module.split(".")
    return "cli" if parts[0] == "cli" else (parts[1] if len(parts) > 1 else "nidtools")


def _layer(package: str) -> int:
    for i, layer in enumerate(LAYERS):
        if package in layer:
            return i
    raise AssertionError(f"nidtools.{package} is in no layer: add it to LAYERS and the README")


def test_every_import_runs_down_the_house():
    graph = _imports(_modules())
    upward = sorted(
        f"{src} -> {dst}"
        for src, dsts in graph.items()
        for dst in dsts
        if _layer(_package(dst)) > _layer(_package(src))
    )
    assert not upward, "imports that run back up:\n" + "\n".join(upward)


def test_slam_rooms_import_only_the_rooms_below():
    upward = _upward_in_slam(_imports(_modules()))
    assert not upward, "slam imports that run back up:\n" + "\n".join(upward)


def test_no_circle_between_modules_or_packages():
    graph = _imports(_modules())
    packages: dict[str, set[str]] = defaultdict(set)
    for src, dsts in graph.items():
        packages[_package(src)] |= {_package(d) for d in dsts} - {_package(src)}
    for name, g in (("modules", graph), ("packages", packages)):
        cycle = _find_cycle(g)
        assert cycle is None, f"a circle between {name}: {' -> '.join(cycle or [])}"


def _find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}  # 1 on the path, 2 done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


MODULE_MAX_LINES = 700
"""A module past this holds more than one job (slam/pipeline.py had grown to 1131
lines and about 15 concerns, config.py to 1196)."""


def test_no_module_is_over_700_lines():
    long = {
        name: n
        for name, path in _modules().items()
        if (n := len(path.read_text().splitlines())) > MODULE_MAX_LINES
    }
    assert not long, f"modules over {MODULE_MAX_LINES} lines: split them by concern: {long}"


def test_the_checker_sees_an_upward_import_and_a_circle():
    """A broken house is caught: slam importing viz runs up; a -> b -> a is a circle."""
    assert _layer("viz") > _layer("slam")
    assert _find_cycle({"a": {"b"}, "b": {"a"}}) == ["a", "b", "a"]
    assert _find_cycle({"a": {"b"}, "b": set()}) is None
    graph_to_tracking = {"nidtools.slam.graph.bundle": {"nidtools.slam.tracking.tracker"}}
    assert _upward_in_slam(graph_to_tracking) == [
        "nidtools.slam.graph.bundle -> nidtools.slam.tracking.tracker"
    ]
    assert not _upward_in_slam({"nidtools.slam.run.pipeline": {"nidtools.slam.system"}})
