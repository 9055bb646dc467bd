"""The package's folders are its layers (docs/architecture.md): every module sits in one, imports only from
its own layer or a lower one, and no two modules import each other, directly or round a circle."""
import ast

from rlstm_utils.core import paths

PACKAGE = paths.PROJECT_ROOT / "rlstm_utils"
# lowest first; the layers on one rank sit side by side and do not import each other; the encounters and
# their studies drive the surveillance service, and explore's replay and the nodes of a multi-node deployment
# drive both, so each sits on a rank above what it drives
RANKS = (("core",), ("data",), ("learning",), ("predictors",), ("studies", "feeds"),
         ("report", "surveillance", "scale"), ("encounters", "screen"), ("explore", "nodes", "evidence"), ("cli",))
RANK = {layer: i for i, layers in enumerate(RANKS) for layer in layers}
TOP = {"__init__", "__main__"}            # the package's own two files


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        yield ".".join(("rlstm_utils", *parts)), path


def _imports(name: str, path, source: str | None = None) -> set:
    """Every module of the package that ``name`` imports, at the top or inside a function."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    known = {m for m, _ in _modules()}
    out = set()
    for node in ast.walk(ast.parse(source or path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            base = package.split(".")[: len(package.split(".")) - node.level + 1] if node.level else []
            module = ".".join([*base, node.module] if node.module else base)
            for alias in node.names:
                full = f"{module}.{alias.name}"
                out.add(full if full in known else module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return {m for m in out if m in known and m != name}


def _layer(name: str) -> str | None:
    parts = name.split(".")
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in RANK) else None


def test_every_module_sits_in_a_layer_folder():
    loose = [str(p.relative_to(PACKAGE)) for m, p in _modules()
             if m != "rlstm_utils" and _layer(m) is None and p.stem not in TOP]
    assert not loose, f"modules outside the layer folders {sorted(RANK)}: {loose}"


def _upward(name: str, deps) -> list:
    here = _layer(name)
    return [f"{name} -> {d}" for d in deps
            if here and _layer(d) and _layer(d) != here and RANK[_layer(d)] >= RANK[here]]


def test_a_module_imports_only_its_own_layer_or_lower_ones():
    wrong = [w for name, path in _modules() for w in _upward(name, _imports(name, path))]
    assert not wrong, "imports from a layer that is not lower:\n" + "\n".join(sorted(wrong))


def test_no_import_circles():
    graph = {name: _imports(name, path) for name, path in _modules()}
    graph = {k: {d for d in v if not k.startswith(d + ".")} for k, v in graph.items()}   # a package's own __init__
    state, circles = {}, []

    def visit(node, stack):
        state[node] = "open"
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == "open":
                circles.append(" -> ".join([*stack[stack.index(dep):], dep]))
            elif dep not in state:
                visit(dep, [*stack, dep])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert not circles, "import circles:\n" + "\n".join(circles)


def test_the_check_sees_an_upward_or_sideways_import():
    """The rule is not vacuous: a data module importing the learning layer, a function-local import of the
    report from the surveillance layer, and one of its own layer's neighbours (allowed)."""
    path = PACKAGE / "data" / "windows.py"
    deps = _imports("rlstm_utils.data.windows", path, "from ..learning import models\nfrom . import geo\n")
    assert deps == {"rlstm_utils.learning.models", "rlstm_utils.data.geo"}
    assert _upward("rlstm_utils.data.windows", deps) == ["rlstm_utils.data.windows -> rlstm_utils.learning.models"]
    deps = _imports("rlstm_utils.surveillance.service", PACKAGE / "surveillance" / "service.py",
                    "def f():\n    from ..report import plots\n    from ..encounters import scenario\n")
    assert sorted(_upward("rlstm_utils.surveillance.service", deps)) == [
        "rlstm_utils.surveillance.service -> rlstm_utils.encounters.scenario",
        "rlstm_utils.surveillance.service -> rlstm_utils.report.plots"]


MAX_SHARE = 0.18          # no folder holds more than this share of the package's Python lines


def _lines_by_folder() -> dict:
    out = {}
    for _, path in _modules():
        parts = path.relative_to(PACKAGE).parts
        folder = parts[0] if len(parts) > 1 else "."
        out[folder] = out.get(folder, 0) + len(path.read_text(encoding="utf-8").splitlines())
    return out


def test_no_folder_outgrows_its_share_of_the_package():
    lines = _lines_by_folder()
    total = sum(lines.values())
    big = {f: f"{n / total:.1%}" for f, n in lines.items() if n > MAX_SHARE * total}
    assert not big, f"folders above {MAX_SHARE:.0%} of the package's {total:,} lines (split by role): {big}"


def test_no_two_modules_share_a_name_outside_cli():
    """``cli/`` names a module after its command; everywhere else a name says one role."""
    seen = {}
    for name, path in _modules():
        if _layer(name) not in (None, "cli") and path.stem != "__init__":
            seen.setdefault(path.stem, []).append(name)
    twice = {stem: names for stem, names in seen.items() if len(names) > 1}
    assert not twice, f"modules with one name in two layers: {twice}"
