"""The kernels' return codes are named once (``methods/compiled/codes.py``) and compared by name:
an AST scan of the compiled layer, of our own methods and of every other module that imports the
compiled layer, for a code compared with (or set to) a bare number, and for a second definition
of a code."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from graspbench.methods.compiled import codes

ROOT = Path(__file__).resolve().parent.parent
CODES_FILE = ROOT / "methods" / "compiled" / "codes.py"
CODE_NAMES = frozenset(name for name, value in vars(codes).items() if name.isupper() and isinstance(value, int))


def _holds_a_code(node: ast.AST) -> bool:
    """``code``, ``something_code`` or ``codes[...]``: where the drivers and kernels keep a code."""
    if isinstance(node, ast.Name):
        return node.id == "code" or node.id.endswith("_code")
    if isinstance(node, ast.Subscript):
        return isinstance(node.value, ast.Name) and node.value.id == "codes"
    return False


def _is_number(node: ast.AST) -> bool:
    return isinstance(node, ast.Constant) and type(node.value) is int


def _assigned_names(target: ast.AST) -> list[str]:
    if isinstance(target, ast.Name):
        return [target.id]
    if isinstance(target, ast.Tuple | ast.List):
        return [name for element in target.elts for name in _assigned_names(element)]
    return []


def problems_in(source: str, defines_codes: bool = False) -> list[str]:
    """Each bare-number code comparison or assignment, and each definition of a code's name."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Compare):
            operands = [node.left, *node.comparators]
            if any(map(_holds_a_code, operands)) and any(map(_is_number, operands)):
                found.append(f"line {node.lineno}: a code compared with a bare number")
        elif isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            if node.value is not None and _is_number(node.value) and any(map(_holds_a_code, targets)):
                found.append(f"line {node.lineno}: a code set to a bare number")
            if not defines_codes:
                for name in (name for target in targets for name in _assigned_names(target)):
                    if name in CODE_NAMES:
                        found.append(f"line {node.lineno}: defines {name}, a code of methods/compiled/codes.py")
    return found


def _scanned_modules() -> list[Path]:
    """The compiled layer, our own methods (its drivers) and every other module that imports the
    compiled layer; not the adapters, whose codes are their solvers' (named in each adapter)."""
    modules = {*(ROOT / "methods" / "compiled").rglob("*.py"), *(ROOT / "methods" / "native").rglob("*.py")}
    for folder in ("methods", "problems", "runners", "report"):
        for path in (ROOT / folder).rglob("*.py"):
            if "methods.compiled" in path.read_text():
                modules.add(path)
    return sorted(modules)


def test_the_scan_sees_bare_codes_and_copies() -> None:
    """The scan itself: it finds each kind of offence (so that the test below can fail)."""
    assert problems_in("if code == 0:\n    pass\n")
    assert problems_in("done = 2 != code\n")
    assert problems_in("codes[i] = 4\n")
    assert problems_in("ray_code = 3\n")
    assert problems_in("IPM_OPTIMAL = 0\n")
    assert problems_in("IPM_OPTIMAL, IPM_CAPPED = 0, 1\n")
    assert not problems_in("if code == IPM_OPTIMAL:\n    pass\ncodes[i] = BATCH_UNBALANCEABLE\nk = 0\n")
    assert not problems_in("IPM_OPTIMAL = 0\n", defines_codes=True)


@pytest.mark.parametrize("path", _scanned_modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_codes_are_named_and_defined_once(path: Path) -> None:
    found = problems_in(path.read_text(), defines_codes=path == CODES_FILE)
    assert not found, f"{path.relative_to(ROOT)}: " + "; ".join(found)


def test_the_scan_covers_the_kernels_and_their_drivers() -> None:
    scanned = {str(p.relative_to(ROOT)) for p in _scanned_modules()}
    for module in (
        "methods/compiled/kernels.py",
        "methods/compiled/cone_kernels.py",
        "methods/compiled/batch_kernel.py",
        "methods/compiled/cone_batch_kernel.py",
        "methods/native/paper_dual.py",
        "methods/native/dual_first_order.py",
        "methods/native/kkt_enum.py",
        "methods/native/socp_ipm.py",
        "runners/bench/pyramid.py",
    ):
        assert module in scanned


def test_the_batches_pass_their_cores_codes_on() -> None:
    """The exact-cone batch writes socp-ipm's code as the grasp's code, the pyramid batch the active
    set's: their codes must be the batch's own."""
    core = (codes.IPM_OPTIMAL, codes.IPM_CAPPED, codes.IPM_INFEASIBLE, codes.IPM_NUMERICAL)
    active_set = (codes.AS_OPTIMAL, codes.AS_CAPPED, codes.AS_INFEASIBLE, codes.AS_NUMERICAL)
    batch = (codes.BATCH_OPTIMAL, codes.BATCH_CAPPED, codes.BATCH_INFEASIBLE, codes.BATCH_NUMERICAL)
    assert core == active_set == batch
    assert codes.BATCH_UNBALANCEABLE not in batch

