"""The written import hierarchies hold: every module of restir_gi_core, addon and addon's
sub-packages imports only modules of lower layers of its package's docstring, at the top of the file,
so no package has an import cycle (function-level imports included); the core never imports bpy
or the add-on, and the add-on never imports the tests."""
import ast
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ["restir_gi_core", "addon", "addon.devtools", "addon.devtools.study"]
TEST_MODULES = {os.path.splitext(f)[0] for f in os.listdir(os.path.join(ROOT, "tests")) if f.endswith(".py")}


def package_dir(pkg: str) -> str:
    return os.path.join(ROOT, *pkg.split("."))


def layers(pkg: str) -> dict:
    """child name -> layer, from the indented lines after 'Import hierarchy' in the package's docstring."""
    doc = ast.get_docstring(ast.parse(open(os.path.join(package_dir(pkg), "__init__.py")).read()))
    out, layer = {}, 0
    for line in doc.split("Import hierarchy", 1)[1].splitlines():
        if line.startswith("    ") and line.strip():
            for name in line.split(","):
                out[name.strip()] = layer
            layer += 1
        elif layer:
            break
    return out


def files(pkg: str):
    """(dotted module name, path) of every file of the package and of its sub-packages."""
    base = package_dir(pkg)
    for d, _dirs, names in os.walk(base):
        for f in names:
            if f.endswith(".py"):
                rel = os.path.relpath(os.path.join(d, f), ROOT)[:-3].replace(os.sep, ".")
                yield rel.removesuffix(".__init__") if f == "__init__.py" else rel, os.path.join(d, f)


def imports(path: str, dotted: str):
    """(absolute dotted target, at module level?) of every import in a file."""
    tree = ast.parse(open(path).read())
    nested = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            nested |= {id(n) for n in ast.walk(node) if n is not node}
    package = dotted if path.endswith("__init__.py") else dotted.rsplit(".", 1)[0]
    for node in ast.walk(tree):
        top = id(node) not in nested
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, top
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(package.split(".")[:len(package.split(".")) - node.level + 1])
                mod = f"{base}.{node.module}" if node.module else base
            else:
                mod = node.module
            if node.module is None:     # from . import a, b: each name may be a module
                for a in node.names:
                    yield f"{mod}.{a.name}", top
            else:
                yield mod, top


def child(pkg: str, dotted: str):
    """The child of pkg that dotted lies in (None: not inside pkg; '' : pkg itself)."""
    if dotted == pkg:
        return ""
    if dotted.startswith(pkg + "."):
        return dotted[len(pkg) + 1:].split(".")[0]
    return None


def problems(pkg: str) -> list:
    order = layers(pkg)
    init_children = {child(pkg, t) for t, _ in imports(os.path.join(package_dir(pkg), "__init__.py"), pkg)} - {None, ""}
    out = []
    for dotted, path in files(pkg):
        me = child(pkg, dotted)
        if me == "":
            continue
        if me not in order:
            out.append(f"{dotted}: {me} is not in the hierarchy of {pkg}")
            continue
        for target, top in imports(path, dotted):
            if child("restir_gi_core", target) is not None or child("addon", target) is not None:
                if not top:
                    out.append(f"{dotted} imports {target} inside a function or class")
            them = child(pkg, target)
            if them is None or them == me:
                continue
            if them == "":        # the package itself: only above everything its __init__ imports
                if any(order.get(c, 0) >= order[me] for c in init_children):
                    out.append(f"{dotted} imports its package {pkg}, whose __init__ imports it back")
            elif them not in order or order[them] >= order[me]:
                out.append(f"{dotted} (layer {order[me]}) imports {target} (layer {order.get(them)})")
    return out


@pytest.mark.parametrize("pkg", PACKAGES)
def test_imports_follow_the_written_hierarchy(pkg):
    found = problems(pkg)
    assert not found, "\n".join(found)


def test_core_never_imports_bpy_and_addon_never_imports_tests():
    for dotted, path in files("restir_gi_core"):
        roots = {t.split(".")[0] for t, _ in imports(path, dotted)}
        assert not roots & {"bpy", "addon", "tests"}, dotted
    for dotted, path in files("addon"):
        roots = {t.split(".")[0] for t, _ in imports(path, dotted)}
        assert not roots & (TEST_MODULES | {"tests"}), (dotted, roots & TEST_MODULES)
        text = open(path).read()
        assert "sys.path.insert" not in text and "sys.path.append" not in text, dotted


def test_the_hierarchy_check_sees_upward_and_function_level_imports(tmp_path):
    """Negative control: gbuffer importing renderer (a higher layer) inside a function."""
    p = tmp_path / "gbuffer.py"
    p.write_text("def f():\n    from .renderer import render_frame\n")
    found = list(imports(str(p), "restir_gi_core.gbuffer"))
    assert found == [("restir_gi_core.renderer", False)]
    order = layers("restir_gi_core")
    assert order["renderer"] > order["gbuffer"]
