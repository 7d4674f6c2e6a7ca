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


# model/'s rooms in the order of the flow: each imports only from itself and the rooms before it. A module at
# model/'s top is ranked by ROOM_OF_TOP (the zoo reads no room, the demo runs them all).
ROOMS = ("windows", "network", "evaluation", "training", "serving")
ROOM_OF_TOP = {"zoo": -1, "demo": len(ROOMS), "__init__": -1}
MOST_MODULES_A_ROOM = 10


def _room(module: str) -> int:
    """The rank of a module ``model.<room>.<name>`` or ``model.<name>`` in the flow."""
    parts = module.split(".")
    if len(parts) < 2:
        return -1
    return ROOMS.index(parts[1]) if parts[1] in ROOMS else ROOM_OF_TOP.get(parts[1], -1)


def model_imports(path: Path, root: Path = REPO) -> list[tuple[int, str]]:
    """(line, absolute module) of every import of a ``model`` module in the source ``path``."""
    package = path.relative_to(root).with_suffix("").parts[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "model"]
        elif isinstance(node, ast.ImportFrom):
            base = ".".join(package[:len(package) - node.level + 1]) if node.level else ""
            module = ".".join(p for p in (base, node.module or "") if p)
            if module.split(".")[0] == "model":
                # `from model.network import calibration` imports the module model.network.calibration
                out += [(node.lineno, f"{module}.{a.name}" if len(module.split(".")) < 3 else module)
                        for a in node.names]
    return out


def back_arrows(root: Path = REPO) -> list[str]:
    """Each import in model/ of a room that comes after the importer's own, as ``file:line: a -> b``."""
    found = []
    for path in sorted((root / "model").rglob("*.py")):
        source = ".".join(path.relative_to(root).with_suffix("").parts)
        for line, module in model_imports(path, root):
            if _room(module) > _room(source):
                found.append(f"{path.relative_to(root).as_posix()}:{line}: {source} -> {module}")
    return found


def test_model_rooms_import_only_from_the_rooms_before_them():
    assert back_arrows() == [], "imports against the flow (windows, network, evaluation, training, serving):\n  " + \
        "\n  ".join(back_arrows())


def test_the_room_order_test_finds_a_back_arrow(tmp_path):
    for room in ("network", "serving"):
        (tmp_path / "model" / room).mkdir(parents=True)
    (tmp_path / "model" / "serving" / "online.py").write_text("from ..network.ptinet import PTINet\n")
    (tmp_path / "model" / "network" / "ptinet.py").write_text("import torch\nfrom model.serving import online\n")
    assert back_arrows(tmp_path) == ["model/network/ptinet.py:2: model.network.ptinet -> model.serving.online"]


def test_every_room_of_model_is_a_known_room_of_a_few_modules():
    rooms = {p.parent.name for p in (REPO / "model").glob("*/*.py")}
    assert rooms == set(ROOMS)
    for room in ROOMS:
        modules = [p for p in (REPO / "model" / room).glob("*.py") if p.name != "__init__.py"]
        assert len(modules) <= MOST_MODULES_A_ROOM, (room, len(modules))
    assert {p.stem for p in (REPO / "model").glob("*.py")} == set(ROOM_OF_TOP)
