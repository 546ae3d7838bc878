"""The committed type stub python/dsr/_core.pyi names every public attribute of the compiled module
(regenerate with scripts/gen_stubs.sh after changing a binding)."""
import ast

from dsr import _core
from tests.conftest import REPO_ROOT


def test_stub_lists_every_public_core_name():
    tree = ast.parse((REPO_ROOT / "python" / "dsr" / "_core.pyi").read_text())
    stubbed = {n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
    stubbed |= {t.id for n in tree.body if isinstance(n, (ast.Assign, ast.AnnAssign))
                for t in (n.targets if isinstance(n, ast.Assign) else [n.target]) if isinstance(t, ast.Name)}
    public = {name for name in dir(_core) if not name.startswith("_")}
    assert public - stubbed == set(), f"regenerate the stub (scripts/gen_stubs.sh): missing {sorted(public - stubbed)}"
