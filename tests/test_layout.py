"""The wall between product and lab: no product module imports from the lab or reads a path under it.

The product is pipeline/, model/, data_manifest/, bench/, tests/ and cli.py (with docs/ and zoo/, which hold no
code); the lab is every other folder the repository tracks, found rather than named here. The scan is static (each source's syntax tree): an import of a lab
package, a string naming a path under a lab folder ("<lab>/..."), or a lab folder's bare name joined into a
path (``ROOT / "<lab>"``, ``Path("<lab>")``) fails the test. Docstrings and comments may point at the lab.
"""
from __future__ import annotations

import ast
import re
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PRODUCT = ("pipeline", "model", "data_manifest", "bench", "tests", "cli.py")
NOT_CODE = ("docs", "zoo")


def lab_folders() -> tuple[str, ...]:
    """The tracked top-level folders that are neither the product nor its documents and models."""
    files = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True).stdout.split()
    tops = {f.split("/", 1)[0] for f in files if "/" in f and not f.startswith(".")}
    return tuple(sorted(tops - set(PRODUCT) - set(NOT_CODE)))


LAB = lab_folders()
PATH_CALLS = {"Path", "PurePath", "open", "joinpath", "join", "glob", "rglob", "load_script", "spec_from_file_location"}


def product_sources() -> list[Path]:
    out = []
    for part in PRODUCT:
        path = REPO / part
        out += [path] if path.is_file() else sorted(path.rglob("*.py"))
    return out


def _docstrings(tree: ast.AST) -> set[int]:
    nodes = (n for n in ast.walk(tree) if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)))
    return {id(n.body[0].value) for n in nodes
            if n.body and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}


def _joined_into_a_path(node: ast.AST, parent: ast.AST | None) -> bool:
    """Whether the string ``node`` is an operand of ``/`` or an argument of a call that opens or joins paths."""
    if isinstance(parent, ast.BinOp) and isinstance(parent.op, ast.Div):
        return True
    if isinstance(parent, ast.Call) and node in parent.args:
        func = parent.func
        return (func.id if isinstance(func, ast.Name) else getattr(func, "attr", None)) in PATH_CALLS
    return False


def lab_references(path: Path, root: Path = REPO, lab: tuple[str, ...] = LAB) -> list[str]:
    """Each place in the source ``path`` that imports from the ``lab`` folders or names a path in them, as
    ``file:line: what``."""
    under_lab = re.compile(rf"(?:^|[/\\])(?:{'|'.join(map(re.escape, lab))})[/\\]")
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    docs, parents, found = _docstrings(tree), {}, []
    for node in ast.walk(tree):
        for child in ast.iter_child_nodes(node):
            parents[id(child)] = node
    where = path.relative_to(root).as_posix()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            modules = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            modules = [node.module or ""]
        else:
            modules = []
        found += [(node.lineno, f"imports {m}") for m in modules if m.split(".")[0] in lab]
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            bare = node.value.strip("/\\") in lab and _joined_into_a_path(node, parents.get(id(node)))
            if bare or under_lab.search(node.value):
                found.append((node.lineno, f"names a lab path {node.value[:80]!r}"))
    return [f"{where}:{line}: {what}" for line, what in sorted(found)]


def test_no_product_module_imports_from_or_reads_the_lab():
    sources = product_sources()
    assert LAB, "no lab folder found beside the product"
    assert len(sources) > 50 and REPO / "cli.py" in sources  # the scan sees the product
    found = [ref for path in sources for ref in lab_references(path)]
    assert not found, (f"the product reaches into the lab ({', '.join(LAB)}), which only the lab may do; load a zoo "
                       "model (model/zoo.py) or the built-in sample instead, or move the code to the lab:\n  "
                       + "\n  ".join(found))


def test_the_scan_finds_an_import_a_path_and_a_joined_folder(tmp_path):
    lab, other = "lab_a", "lab_b"
    source = tmp_path / "probe.py"
    source.write_text(f'"""Docstrings may say {lab}/x.md."""\nimport {lab}.jaad\nfrom {other} import x\n'
                      f'A = "{lab}/jaad/tries.md"\nB = ROOT / "{other}" / "jaad"\nC = report["{other}"]\n',
                      encoding="utf-8")
    found = lab_references(source, tmp_path, lab=(lab, other))
    assert [f.split(": ", 1)[0] for f in found] == ["probe.py:2", "probe.py:3", "probe.py:4", "probe.py:5"], found
