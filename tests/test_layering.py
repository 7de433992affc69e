"""The house rules, read off the source: arrows point down only and never in a circle.

``twinbody_gym`` (world, env, analytic model, solver, library, expert) below ``agents/`` below the
scripts; the env never imports the solver; the analytic model and the solver run without MuJoCo.
Every import counts, also those inside functions (only ``if TYPE_CHECKING:`` blocks do not).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    files = [*(ROOT / "twinbody_gym").rglob("*.py"), *(ROOT / "agents").rglob("*.py")]
    files += [ROOT / "train.py", ROOT / "evaluate.py", *(ROOT / "bench").glob("*.py")]
    return {_module_name(p): p for p in files if p.name != "__main__.py"}


MODULES = _modules()


def _is_type_checking(node: ast.If) -> bool:
    return isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"


def _imports(path: Path) -> set[str]:
    """Every module ``path`` imports (a name imported from a package is its submodule, if one)."""
    out: set[str] = set()
    package = _module_name(path) if path.name == "__init__.py" else _module_name(path).rpartition(".")[0]

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node):
            return
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(
                    package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else [])
                )
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                out.add(sub if sub in MODULES else base)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(ast.parse(path.read_text()))
    return out


GRAPH = {name: _imports(path) for name, path in MODULES.items()}


def _reaches(start: str, prefixes: tuple[str, ...], through: str = "", exact: bool = False) -> list[str]:
    """A chain of imports from ``start`` to a module starting with one of ``prefixes`` (``exact``:
    one of them; empty if none), following only modules of the project (``through``: and only
    those starting with it)."""
    seen, stack = {start}, [[start]]
    while stack:
        chain = stack.pop()
        for m in sorted(GRAPH.get(chain[-1], ())):
            if any(m == p or (not exact and m.startswith(p + ".")) for p in prefixes):
                return [*chain, m]
            if m in GRAPH and m not in seen and m.startswith(through):
                seen.add(m)
                stack.append([*chain, m])
    return []


def test_the_package_has_no_import_circle() -> None:
    for name in MODULES:
        if name.startswith(("twinbody_gym", "agents")):
            chain = _reaches(name, (name,), through=name.split(".")[0], exact=True)
            assert not chain, f"import circle: {' -> '.join(chain)}"


@pytest.mark.parametrize("name", [m for m in MODULES if m.startswith("twinbody_gym")])
def test_the_package_imports_nothing_above_it(name: str) -> None:
    chain = _reaches(name, ("agents", "train", "evaluate", "bench", "torch", "stable_baselines3", "sb3_contrib"))
    assert not chain, " -> ".join(chain)


@pytest.mark.parametrize(
    ("module", "forbidden"),
    [
        (
            "twinbody_gym.envs.twinbody_v0",
            ("twinbody_gym.ocp", "twinbody_gym.library", "twinbody_gym.expert", "twinbody_gym.dynamics", "casadi"),
        ),
        (
            "twinbody_gym.envs.twinbody_goal_v0",
            ("twinbody_gym.ocp", "twinbody_gym.library", "twinbody_gym.expert", "twinbody_gym.dynamics", "casadi"),
        ),
        ("twinbody_gym.goals", ("mujoco", "casadi", "twinbody_gym.envs", "twinbody_gym.ocp")),
        ("twinbody_gym.dynamics", ("mujoco", "twinbody_gym.model", "twinbody_gym.envs")),
        ("twinbody_gym.ocp", ("mujoco", "twinbody_gym.envs", "twinbody_gym.library", "twinbody_gym.expert")),
        ("twinbody_gym.library.plans", ("mujoco", "twinbody_gym.expert")),
        ("twinbody_gym.expert", ("mujoco", "twinbody_gym.envs", "twinbody_gym.parallel", "twinbody_gym.replanning")),
        ("twinbody_gym.replanning", ("mujoco", "twinbody_gym.envs", "twinbody_gym.parallel")),
        ("twinbody_gym.observation", ("mujoco",)),
        ("twinbody_gym.parallel", ("twinbody_gym",)),
        ("agents", ("train", "evaluate", "bench")),
    ],
)
def test_each_room_imports_only_what_is_below_it(module: str, forbidden: tuple[str, ...]) -> None:
    for name in [m for m in MODULES if m == module or m.startswith(module + ".")]:
        chain = _reaches(name, forbidden, through="twinbody_gym" if module.startswith("twinbody_gym") else "")
        assert not chain, " -> ".join(chain)
