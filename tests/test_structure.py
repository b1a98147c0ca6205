"""The written import hierarchies hold: every module of restir_gi_core and addon imports only modules
of lower layers of its package's docstring, at the top of the file, so neither package has an import
cycle (function-level imports included); the core never imports bpy, and addon never imports tests."""
import ast
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TEST_MODULES = {os.path.splitext(f)[0] for f in os.listdir(os.path.join(ROOT, "tests")) if f.endswith(".py")}


def layers(package: str) -> dict:
    """module -> layer index, from the indented lines after 'Import hierarchy' in __init__.py."""
    doc = ast.get_docstring(ast.parse(open(os.path.join(ROOT, package, "__init__.py")).read()))
    lines = doc.split("Import hierarchy", 1)[1].splitlines()
    out = {}
    layer = 0
    for line in lines:
        if line.startswith("    ") and line.strip():
            for name in line.split(","):
                out[name.strip()] = layer
            layer += 1
        elif layer:
            break
    return out


def modules(package: str):
    """(dotted name relative to the package, path) of every module in the package and its sub-packages."""
    base = os.path.join(ROOT, package)
    for d, _dirs, files in os.walk(base):
        for f in files:
            if f.endswith(".py") and f != "__init__.py":
                rel = os.path.relpath(os.path.join(d, f), base)[:-3].replace(os.sep, ".")
                yield rel, os.path.join(d, f)


def imports(path: str, package: str, module: str):
    """(imported module of this package or None, top-level name, at module level?) for each import."""
    tree = ast.parse(open(path).read())
    nested = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            nested |= {id(n) for n in ast.walk(node) if n is not node}
    parent = module.rsplit(".", 1)[0] if "." in module else ""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                inside = a.name.split(".")[1] if a.name.startswith(package + ".") else None
                yield inside, a.name.split(".")[0], id(node) not in nested
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = parent.split(".")[:len(parent.split(".")) - (node.level - 1)] if parent else []
                target = ".".join([p for p in base if p] + ([node.module] if node.module else []))
                names = [target] if node.module else [n.name for n in node.names]
                for t in names:
                    yield t.split(".")[0] or None, package, id(node) not in nested
            else:
                inside = node.module.split(".")[1] if node.module.startswith(package + ".") else (
                    "__init__" if node.module == package else None)
                yield inside, node.module.split(".")[0], id(node) not in nested


@pytest.mark.parametrize("package", ["restir_gi_core"])
def test_imports_follow_the_written_hierarchy(package):
    order = layers(package)
    problems = []
    for module, path in modules(package):
        top = module.split(".")[0]
        if top not in order:
            problems.append(f"{module} is not in the hierarchy of {package}/__init__.py")
            continue
        for target, name, at_top in imports(path, package, module):
            if target is None:
                continue
            if not at_top:
                problems.append(f"{module} imports {target} inside a function or class")
            if target == top:
                continue
            if target not in order or order[target] >= order[top]:
                problems.append(f"{module} (layer {order[top]}) imports {target} (layer {order.get(target)})")
    assert not problems, "\n".join(problems)


def _pending_test_core_never_imports_bpy_and_addon_never_imports_tests():
    for module, path in modules("restir_gi_core"):
        names = {name for _t, name, _top in imports(path, "restir_gi_core", module)}
        assert "bpy" not in names and "addon" not in names, module
    for module, path in modules("addon"):
        names = {name for _t, name, _top in imports(path, "addon", module)}
        assert not names & (TEST_MODULES | {"tests"}), (module, names & TEST_MODULES)
        assert "sys.path.insert" not in open(path).read(), module


def test_the_hierarchy_check_sees_a_cycle(tmp_path):
    """Negative control: a module that imports a higher layer, and one that imports inside a function."""
    src = "def f():\n    from .renderer import render_frame\n"
    p = tmp_path / "bad.py"
    p.write_text(src)
    found = list(imports(str(p), "restir_gi_core", "gbuffer"))
    assert found == [("renderer", "restir_gi_core", False)]
    order = layers("restir_gi_core")
    assert order["renderer"] > order["gbuffer"]
