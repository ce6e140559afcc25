"""The package's shape: a light library import, an import graph without cycles, one meaning per name."""

from __future__ import annotations

import ast
import io
import re
import subprocess
import sys
import tokenize
from pathlib import Path

import pytest
from conftest import ROOT
from gymnasium import spaces

PACKAGES = ("sb3_penguin", "penguin_envs")
SIMULATORS = ("mpe2", "pettingzoo", "highway_env", "supersuit")


@pytest.mark.parametrize(
    "statement", ["import sb3_penguin", "import penguin_envs", "import sb3_penguin, penguin_envs"]
)
def test_the_library_imports_no_simulator(statement: str) -> None:
    """A user who brings their own graph env pays for none of ours (fresh interpreter)."""
    code = f"import sys\n{statement}\nprint(sorted(m for m in {SIMULATORS!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_building_an_env_does_import_its_simulator() -> None:
    """Negative control of the test above: the check sees a simulator when one is imported."""
    code = "import sys, penguin_envs\npenguin_envs.parallel_env('Spread-v0')\nprint('mpe2' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.stdout.strip() == "True", out.stderr


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """Every import between the package's modules, at any depth (function-local ones included)."""
    modules = {module_name(p): p for package in PACKAGES for p in (ROOT / package).rglob("*.py")}
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        tree = ast.parse(path.read_text())
        # Imports under `if TYPE_CHECKING:` are never executed, so they cannot form a runtime cycle.
        type_only = {
            id(inner)
            for node in ast.walk(tree)
            if isinstance(node, ast.If)
            and ast.unparse(node.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING")
            for inner in ast.walk(node)
        }
        for node in ast.walk(tree):
            if id(node) in type_only:
                continue
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(
                        package.split(".")[: len(package.split(".")) - node.level + 1]
                        + ([base] if base else [])
                    )
                targets = [
                    f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base
                    for alias in node.names
                ]
            graph[name] |= {t for t in targets if t in modules and t != name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for target in sorted(graph[node]):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def test_no_import_cycles() -> None:
    graph = import_graph()
    assert "penguin_envs.families" in graph["penguin_envs.vec_env"]  # the graph is really read
    assert cycles(graph) == []


def test_the_cycle_finder_finds_a_cycle() -> None:
    """Negative control: a -> b -> c -> a, with a function-local-style extra edge."""
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_the_library_never_imports_the_experiments() -> None:
    graph = import_graph()
    library = [name for name in graph if not name.startswith("sb3_penguin.experiments")]
    leaks = {
        name: sorted(t for t in graph[name] if t.startswith("sb3_penguin.experiments")) for name in library
    }
    assert {name: targets for name, targets in leaks.items() if targets} == {}


# --- one meaning per name ----------------------------------------------------------------------

#: The names of the symmetry-score build setting (``"learned"``, a float, a callable), which the
#: per-node alpha it yields does not reuse.
SETTING_NAMES = ("symmetry_score", "symmetry_scores")


def names_reusing_the_setting(tree: ast.AST) -> list[str]:
    """Functions named after the setting, forward passes that take alpha under its name, and tensor
    fields named after it."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            if node.name in SETTING_NAMES:
                found.append(f"def {node.name}")
            arguments = node.args.posonlyargs + node.args.args + node.args.kwonlyargs
            if node.name in ("forward", "branches") and any(a.arg in SETTING_NAMES for a in arguments):
                found.append(f"{node.name}(symmetry_score)")
        elif isinstance(node, ast.ClassDef):
            for statement in node.body:
                if (
                    isinstance(statement, ast.AnnAssign)
                    and isinstance(statement.target, ast.Name)
                    and statement.target.id in SETTING_NAMES
                    and "Tensor" in ast.unparse(statement.annotation)
                ):
                    found.append(f"{node.name}.{statement.target.id}")
    return found


def test_symmetry_score_names_the_setting_and_alpha_the_tensor() -> None:
    reused = {
        str(path.relative_to(ROOT)): names
        for package in PACKAGES
        for path in sorted((ROOT / package).rglob("*.py"))
        if (names := names_reusing_the_setting(ast.parse(path.read_text())))
    }
    assert reused == {}
    from sb3_penguin.networks import GraphNetwork, GraphOutput
    from sb3_penguin.policies import GraphActorCriticPolicy

    assert GraphOutput._fields == ("h", "u", "alpha")
    for owner in (GraphNetwork, GraphActorCriticPolicy):
        assert callable(owner.node_alpha) and not any(hasattr(owner, name) for name in SETTING_NAMES)


def test_the_name_check_finds_a_reused_name() -> None:
    """Negative control: each of the three kinds of reuse is found."""
    source = (
        "class Output(NamedTuple):\n    symmetry_score: th.Tensor\n"
        "class Net:\n    def forward(self, x, symmetry_score=None): ...\n"
        "    def symmetry_scores(self, x): ...\n"
    )
    assert names_reusing_the_setting(ast.parse(source)) == [
        "Output.symmetry_score",
        "forward(symmetry_score)",
        "def symmetry_scores",
    ]


def test_the_policy_names_its_model_apart_from_the_callbacks_algorithm() -> None:
    """``model`` is SB3's algorithm (``BaseCallback.model``); the policy's registry row is ``model_name``."""
    from penguin_envs.graph import graph_space
    from sb3_penguin.policies import E2GN2Policy

    policy = E2GN2Policy(graph_space(3, 2), spaces.Box(-1, 1, (2,)), lambda _: 3e-4)
    assert policy.model_name == E2GN2Policy.default_model_name == "e2gn2"
    assert not hasattr(policy, "model") and not hasattr(E2GN2Policy, "default_model")
    assert policy._get_constructor_parameters()["model_name"] == "e2gn2"


#: ``backend`` could mean the kernel (``edge_kernel.Kernel``), the simulator
#: (``make_vec_env(simulator=...)``) or a grid's executor (``run_grid(executor=...)``): the packages
#: say those three words, and ``backend`` only in its deprecated spellings, each where it is kept
#: working, as ``(module, top-level definition)``.
BACKEND_ALIASES = {
    ("penguin_envs/vec_env.py", "make_vec_env"),
    ("sb3_penguin/experiments/train.py", "build_parser"),
    ("sb3_penguin/experiments/run_config.py", "RECORDED_ALIASES"),
    ("sb3_penguin/experiments/reproduce/cli.py", "build_parser"),
    ("sb3_penguin/experiments/reproduce/runner.py", "run_grid"),
}
BACKEND = re.compile("backend", re.IGNORECASE)


def _words(node: ast.AST) -> list[str]:
    """The names a node gives or uses, and its text if it is a string."""
    if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
        return [node.name]
    if isinstance(node, ast.alias):
        return [node.name, node.asname or ""]
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    attribute = {ast.Name: "id", ast.Attribute: "attr", ast.arg: "arg", ast.keyword: "arg"}.get(type(node))
    return [getattr(node, attribute) or ""] if attribute else []


def _owner(statement: ast.stmt) -> str:
    if isinstance(statement, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
        return statement.name
    if isinstance(statement, (ast.Assign, ast.AnnAssign)):
        return ast.unparse(statement.targets[0] if isinstance(statement, ast.Assign) else statement.target)
    return f"line {statement.lineno}"


def backend_mentions(source: str) -> list[tuple[str, str]]:
    """Every name, string and comment of ``source`` that says backend (any case), with the
    top-level definition or assignment that holds it."""
    tree = ast.parse(source)
    hits = [
        (node.lineno, word)
        for node in ast.walk(tree)
        if hasattr(node, "lineno")
        for word in _words(node)
        if BACKEND.search(word)
    ]
    hits += [
        (token.start[0], token.string)
        for token in tokenize.generate_tokens(io.StringIO(source).readline)
        if token.type == tokenize.COMMENT and BACKEND.search(token.string)
    ]
    spans = [(s.lineno, s.end_lineno or s.lineno, _owner(s)) for s in tree.body]
    owner = {line: name for first, last, name in spans for line in range(first, last + 1)}
    return sorted({(owner.get(line, f"line {line}"), word) for line, word in hits})


def test_backend_is_left_only_in_its_deprecated_spellings() -> None:
    found = {
        (path.relative_to(ROOT).as_posix(), owner)
        for package in PACKAGES
        for path in sorted((ROOT / package).rglob("*.py"))
        for owner, _ in backend_mentions(path.read_text())
    }
    assert found - BACKEND_ALIASES == set()
    assert found == BACKEND_ALIASES  # and each deprecated spelling is still there


def test_the_backend_check_finds_names_strings_and_comments() -> None:
    """Negative control: a constant, a parameter, a docstring and a comment are each found."""
    source = (
        'BACKENDS = ("local", "ray")\n'
        "def run(backend):  # one Ray backend\n"
        '    """Run on ``backend``."""\n'
        "    return kernel\n"
    )
    assert backend_mentions(source) == [
        ("BACKENDS", "BACKENDS"),
        ("run", "# one Ray backend"),
        ("run", "Run on ``backend``."),
        ("run", "backend"),
    ]
