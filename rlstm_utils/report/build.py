"""The report: the chapters' notebooks run headless by papermill, for each dataset.

Writes under ``reports/`` (or ``--out``):

* ``<dataset>/NN_name.ipynb`` -- the executed notebooks, and their HTML
  (``.html`` with code, ``.nocode.html`` without);
* ``figures/``, ``results/`` -- written by the notebooks themselves;
* ``index.html`` -- one page with the headline tables and figures;
* ``manifest.json`` -- commit, profile, parameters, package versions, wall times, the folder's size.

With ``jobs > 1`` the notebooks are tasks on that many worker processes
(:mod:`rlstm_utils.report.schedule`): a dataset's chapters in order, the datasets and
chapter 7's default model side by side.

A run first removes ``index.html`` and ``manifest.json``; they are written
only when every notebook succeeded, so a failed run never leaves a report
that looks complete. On failure the executed notebook stays for inspection
and the error names the notebook and the cell.
"""
from __future__ import annotations

import json
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path

from ..core import paths, profiles
from ..core.errors import ReportError
from ..learning.checkpoints import git_commit
from . import solutions
from .chapters import NOTEBOOKS, ONCE, notebooks_for
from .schedule import SOLUTIONS

PACKAGES = ("torch", "numpy", "pandas", "scipy", "matplotlib", "plotly", "ipywidgets", "traffic", "pyproj",
            "filterpy", "papermill", "nbconvert", "rlstm-utils")


def warm_default_model() -> float:
    """Train (or load) the learned model chapter 7 runs, :func:`rlstm_utils.studies.default_model.load_default_mixture`
    ``("at")``, so that chapter 7 finds it cached; returns the seconds it took. A task of its own in a
    parallel report (:mod:`rlstm_utils.report.schedule`), beside the datasets' chapters."""
    import torch

    from ..studies import default_model

    tic = time.perf_counter()
    torch.set_num_threads(1)
    default_model.load_default_mixture("at")
    return round(time.perf_counter() - tic, 2)


def _quiet_imports() -> None:
    """jsonschema (under nbformat) imports rfc3987_syntax when it is installed, to check "iri" formats
    that notebooks never use; building its grammar takes ~2.4 s in every process that reads a
    notebook. Marked missing here, jsonschema skips it (the report's own processes only)."""
    sys.modules.setdefault("rfc3987_syntax", None)


def parameters_for(dataset: str, profile: str, out: Path, data_root, params: dict | None = None) -> dict:
    """What the report gives the notebooks of ``dataset`` (each takes the ones it declares). Folders inside
    the project go relative to the notebooks' folder (the kernels' working directory), so an executed
    chapter names no folder of the machine that built it; progress bars are off (a bar is noise on a page)."""
    return dict(dataset=dataset, profile=profile, reports_root=_from_notebooks(out),
                data_root=_from_notebooks(data_root) if data_root else "", progress=False, **(params or {}))


def _from_notebooks(folder) -> str:
    p = Path(folder).resolve()
    try:
        p.relative_to(paths.PROJECT_ROOT)
    except ValueError:
        return str(p)
    return os.path.relpath(p, paths.NOTEBOOKS)


def run_notebook(dataset: str, name: str, parameters: dict, out: Path, source: Path | None = None) -> float:
    """Execute chapter ``name`` for ``dataset`` into ``out/dataset/name.ipynb`` and export its HTML;
    returns the seconds papermill took. Raises :class:`ReportError` naming the notebook and cell."""
    tic = time.perf_counter()
    path = Path(source or paths.NOTEBOOKS) / f"{name}.ipynb"
    execute(path, out / dataset / f"{name}.ipynb", parameters, f"[{dataset}] notebook {name}")
    return round(time.perf_counter() - tic, 2)


def run_solutions(chapter: str, parameters: dict, out: Path) -> float:
    """Execute ``chapter``'s worked solutions into ``out/solutions/`` (:func:`.solutions.job`); the seconds it took."""
    tic = time.perf_counter()
    execute(*solutions.job(chapter, parameters, out))
    return round(time.perf_counter() - tic, 2)


def execute(path: Path, target: Path, parameters: dict, label: str) -> None:
    """papermill runs ``path`` into ``target`` (in the notebooks' folder, each notebook given the ``parameters`` it
    declares), then its provenance is made relative and its HTML exported. :class:`ReportError` names ``label``
    and the cell."""
    _quiet_imports()
    import papermill as pm

    from .warmkernels import WarmKernelManager

    target.parent.mkdir(parents=True, exist_ok=True)
    declared = pm.inspect_notebook(str(path))
    given = {k: v for k, v in parameters.items() if k in declared}    # each notebook gets its own
    try:
        pm.execute_notebook(path, target, parameters=given,
                            cwd=str(paths.NOTEBOOKS), progress_bar=False, kernel_name="python3",
                            extra_arguments=["--IPKernelApp.log_level=ERROR"],
                            kernel_manager_class=WarmKernelManager,   # as usual without a zygote
                            store_widget_state=False)   # an explore widget's state holds its JavaScript (MBs)
    except pm.PapermillExecutionError as exc:
        raise ReportError(f"{label} failed in cell {exc.cell_index} "
                          f"(execution count {exc.exec_count}): {exc.ename}: {exc.evalue}\n"
                          f"  the executed notebook is kept at {target}") from None
    _relative_provenance(target)
    _convert(target)


def _relative_provenance(nb_path: Path) -> None:
    """papermill records the notebook's input and output paths: those inside the project, made relative to it."""
    import nbformat

    nb = nbformat.read(nb_path, as_version=4)
    meta = nb.metadata.get("papermill", {})
    for key in ("input_path", "output_path"):
        if meta.get(key):
            meta[key] = paths.shown(meta[key])
    nbformat.write(nb, nb_path)


def run_dataset(dataset: str, profile: str, out: Path, data_root: Path | None, notebooks=None,
                params: dict | None = None, source: Path | None = None) -> dict:
    """Run the notebooks for one dataset in order, in this process; stop at the first failure.

    Returns {"timings": {notebook: seconds}, "parameters": {...}} or raises :class:`ReportError`
    naming the notebook and cell.
    """
    from .warmkernels import warm_kernels

    parameters = parameters_for(dataset, profile, out, data_root, params)
    timings = {}
    notebooks = notebooks_for(dataset, notebooks or paper_chapters(params))
    with warm_kernels():
        for k, name in enumerate(notebooks):
            print(f"[{dataset}] {k + 1}/{len(notebooks)} {name} ...", flush=True)
            timings[name] = run_notebook(dataset, name, parameters, out, source)
            print(f"[{dataset}] {k + 1}/{len(notebooks)} {name} done in {timings[name]:.1f} s", flush=True)
    return dict(timings=timings, parameters=parameters)


MATHJAX = Path(__file__).with_name("static") / "mathjax-tex-svg.js"
PLOTLY_JS = "plotly.min.js"            # copied from the plotly package into the report's static/ folder
PLOT_DIV = 'class="plotly-graph-div"'  # an interactive figure (rlstm_utils.explore.display)
MATHJAX_CONFIG = ("<script>window.MathJax = {tex: {inlineMath: [['$', '$'], ['\\\\(', '\\\\)']], "
                  "displayMath: [['$$', '$$'], ['\\\\[', '\\\\]']], processEscapes: true}};</script>")


# nbconvert's loader of mermaid diagrams: a module script importing mermaid.js from a CDN when a page has one
MERMAID = re.compile(r'<script type="module">\s*document\.addEventListener\("DOMContentLoaded", async \(\) => \{\s*'
                     r'const diagrams = document\.querySelectorAll\("\.jp-Mermaid.*?</script>', re.S)
# what a page loading from the network contains
NETWORK = re.compile(r'<script[^>]+src="https?:|import\(\s*"https?:|"https?://cdn', re.I)


# a tqdm bar as it reaches a file: "desc:  42%|████      | 42/100 [00:10<00:14,  4.1it/s]", or,
# without a total, "desc: 42it [00:10,  4.1it/s]"
PROGRESS_BAR = re.compile(r"\d{1,3}%\|.*\|\s*\S+/\S+\s*\[.*\]|\d+(?:\.\d+)?[kMGT]?it \[\d+:\d\d")
WIDGET = "application/vnd.jupyter.widget-view+json"


def _is_bar(segment: str) -> bool:
    return bool(PROGRESS_BAR.search(segment))


def _strip_bars(text: str) -> str:
    """``text`` without its progress bars. A bar redraws itself after a carriage return, so each
    line is read as a terminal would show it: the last piece after a ``\\r`` that is not a bar."""
    lines = []
    for line in text.split("\n"):
        pieces = line.split("\r")
        kept = [p for p in pieces if p and not _is_bar(p)]
        if kept:
            lines.append(kept[-1])
        elif not any(pieces):
            lines.append("")                 # a line that was blank stays blank
    return "\n".join(lines)


def tidy_outputs(nb, stderr: bool = True):
    """The executed notebook as a reader should see it, for the HTML export (the ``.ipynb`` keeps
    everything): without progress bars (tqdm writes them to stdout or stderr, or as a widget),
    without outputs left empty (a bar's final newline, a display with no data) and, with
    ``stderr=False``, without any stderr stream; an interactive widget (:mod:`rlstm_utils.explore`) shows
    its still, and the widget state, which needs a kernel, is dropped. Consecutive streams are merged, so
    one ``print`` after a bar is one block. Returns a new notebook; ``nb`` is left as it is."""
    import copy

    nb = copy.deepcopy(nb)
    nb.metadata.pop("widgets", None)           # widget state: nbconvert would load its manager from a CDN
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        outputs = []
        for out in cell.get("outputs", []):
            kind = out.get("output_type")
            if kind == "stream":
                if out.get("name") == "stderr" and not stderr:
                    continue
                last = outputs[-1] if outputs else None
                if last is not None and last.get("output_type") == "stream" and last.get("name") == out.get("name"):
                    last["text"] += out.get("text", "")        # a bar and its closing newline: one line
                    continue
            elif kind in ("display_data", "execute_result"):
                data = out.get("data", {})
                plain = data.get("text/plain", "")
                plain = "".join(plain) if isinstance(plain, list) else plain
                if WIDGET in data and _is_bar(plain):
                    continue                                   # tqdm.auto's widget bar
                if WIDGET in data and "text/html" in data:
                    del data[WIDGET]                           # an explore widget: its still (no CDN)
                if not any(v for k, v in data.items() if k != "text/plain") and not plain.strip():
                    continue                                   # nothing to show
            outputs.append(out)
        for out in outputs:
            if out.get("output_type") == "stream":
                out["text"] = _strip_bars(out.get("text", ""))
        cell["outputs"] = [o for o in outputs if o.get("output_type") != "stream" or o["text"].strip()]
    return nb


NO_ALT = "No description has been provided for this image"     # what nbconvert writes when there is none


class _AltWarning:
    """Drops nbconvert's "Alternative text is missing" warning: :func:`describe_images` gives those images
    their text right after the export."""

    @staticmethod
    def filter(record) -> bool:
        return "Alternative text is missing" not in record.getMessage()


def describe_images(html: str) -> str:
    """Every image without alternative text (a figure output: nbconvert gives it none) described by the
    section it illustrates, ``Figure: <heading>`` for the closest heading above it, so a screen reader
    says which figure it is. Images with their own text (a diagram in a markdown cell) keep it."""
    from bs4 import BeautifulSoup

    soup = BeautifulSoup(html, features="html.parser")
    heading, changed = "", False
    for elem in soup.find_all(["h1", "h2", "h3", "h4", "img"]):
        if elem.name != "img":
            heading = " ".join(elem.get_text(" ").replace("\u00b6", "").split())
        elif elem.get("alt") in (None, "", NO_ALT):
            elem["alt"] = f"Figure: {heading}" if heading else "Figure"
            changed = True
    return str(soup) if changed else html


def _convert(nb_path: Path, mathjax_url: str = "../static/mathjax-tex-svg.js",
             plotly_url: str = f"../static/{PLOTLY_JS}"):
    """HTML with and without code; equations typeset by the bundled MathJax, interactive figures drawn by
    the report's copy of plotly.js (loaded only by a page that has one; both work offline).
    Both leave out progress bars and empty outputs (:func:`tidy_outputs`); the one without code,
    written for readers, leaves out stderr too."""
    import nbformat
    from nbconvert import HTMLExporter

    nb = nbformat.read(nb_path, as_version=4)
    for exclude, suffix in ((False, ".html"), (True, ".nocode.html")):
        exporter = HTMLExporter(exclude_input=exclude, exclude_input_prompt=exclude,
                                exclude_output_prompt=exclude, mathjax_url=mathjax_url)
        exporter.log.addFilter(_AltWarning)
        body, _ = exporter.from_notebook_node(tidy_outputs(nb, stderr=not exclude))
        body = describe_images(body)
        body = body.replace(f'<script src="{exporter.require_js_url}"></script>', "", 1)   # from a CDN; unused
        body = MERMAID.sub("", body, count=1)      # loads mermaid from a CDN for diagrams no chapter has
        body = body.replace(f'<script src="{mathjax_url}"> </script>',
                            f'{MATHJAX_CONFIG}<script src="{mathjax_url}"></script>', 1)
        body = body.replace('href="../docs/', 'href="../../docs/')   # chapters link docs/ from notebooks/
        body = solutions.link(body)                                   # and their worked solutions, executed here
        if PLOT_DIV in body:
            body = body.replace("</head>", f'<script src="{plotly_url}"></script>\n</head>', 1)
        nb_path.with_suffix(suffix).write_text(body)


def rerender(out: Path) -> list[Path]:
    """The HTML of every executed chapter already in the report folder ``out`` exported again (after a change
    to the export), running nothing; the executed notebooks, figures, results and manifest are left as they
    are. Returns the notebooks exported."""
    out = Path(out)
    done = sorted(p for p in out.glob("*/*.ipynb") if p.parent.name != "static")
    if not done:
        raise ReportError(f"{out}: no executed chapters (<dataset>/NN_name.ipynb) to export again")
    (out / "static").mkdir(exist_ok=True)
    shutil.copy(MATHJAX, out / "static" / MATHJAX.name)
    for nb_path in done:
        _convert(nb_path)
    if any(PLOT_DIV in p.read_text(encoding="utf-8") for p in out.glob("*/*.html")):
        copy_plotly(out / "static")              # a page with an interactive figure loads it
    return done


def copy_plotly(folder: Path) -> Path:
    """The plotly package's plotly.js into ``folder`` (once per report: every page shares it)."""
    try:
        import plotly
    except ImportError:
        raise ReportError("plotly is not installed: pip install -r requirements.txt") from None
    src = Path(plotly.__file__).with_name("package_data") / PLOTLY_JS
    target = Path(folder) / PLOTLY_JS
    if not target.exists() or target.stat().st_size != src.stat().st_size:
        shutil.copy(src, target)
    return target


def versions() -> dict:
    out = {"python": platform.python_version()}
    for p in PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = None
    return out


def run(profile: str = "paper", datasets=paths.DATASETS, out: Path | None = None,
        data_root: Path | None = None, jobs: int = 2, params: dict | None = None,
        source: Path | None = None, chapters=None, with_solutions: bool | None = None) -> Path:
    """Run everything and write the report; returns the path of ``index.html``.

    ``params`` go to every notebook that declares them, e.g.
    ``{"normalisation": "history"}`` for chapter 2. ``chapters``: the notebooks to run (names of
    :data:`NOTEBOOKS`, in order; default :func:`paper_chapters`). ``with_solutions``: also run the chapters' worked
    solutions (:mod:`.solutions`); default: in a paper-profile report without ``params`` (the tests run them on
    the quick report themselves).
    """
    chapters = tuple(chapters) if chapters else paper_chapters(params)
    unknown = [c for c in chapters if c not in NOTEBOOKS]
    if unknown:
        raise ReportError(f"unknown chapter(s) {unknown}; the chapters are {', '.join(NOTEBOOKS)}")
    out = Path(out or paths.REPORTS).resolve()
    out.mkdir(parents=True, exist_ok=True)
    data_root = Path(data_root).resolve() if data_root else None   # notebooks run in notebooks/
    previous = _previous_manifest(out)                             # its timings order the tasks
    for stale in ("index.html", "manifest.json"):
        (out / stale).unlink(missing_ok=True)
    started = time.perf_counter()
    (out / "static").mkdir(exist_ok=True)
    shutil.copy(MATHJAX, out / "static" / MATHJAX.name)
    copy_plotly(out / "static")
    if with_solutions is None:
        with_solutions = profile == "paper" and not params
    solved = solutions.wanted(chapters, datasets) if with_solutions else {}
    runs = _run_parallel(profile, list(datasets), out, data_root, jobs, params, source, chapters, previous, solved)
    solved_s = runs.pop(SOLUTIONS, {})
    total = time.perf_counter() - started
    commit = git_commit()
    kept = _kept_from(previous, profile, params, chapters)
    manifest = dict(
        created=datetime.now(UTC).isoformat(timespec="seconds"),
        commit=commit, dirty=_dirty(), profile=profile, datasets=list(datasets),
        command=" ".join(["python -m rlstm_utils", *sys.argv[1:]]), wall_s_total=round(total, 1),
        wall_s={ds: {**kept.get("wall_s", {}).get(ds, {}), **runs[ds]["timings"]} for ds in datasets},
        made={ds: {**kept.get("made", {}).get(ds, {}), **{c: commit for c in runs[ds]["timings"]}} for ds in datasets},
        parameters={ds: {k: _relative(v) if k.endswith("_root") else v for k, v in runs[ds]["parameters"].items()}
                    for ds in datasets},
        settings=profiles.resolve(profile).to_dict(), normalisation=(params or {}).get("normalisation", "train"),
        packages=versions(), machine=dict(cpus=os.cpu_count(), platform=platform.platform()),
        warm_default_model_s={ds: runs[ds]["warm_s"] for ds in datasets if runs[ds].get("warm_s") is not None},
        solutions_s={**kept.get("solutions_s", {}), **solved_s},
        validation_choices={**kept.get("validation_choices", {}),
                            **_validation_choices(out, [ds for ds in datasets if "06_beyond" in runs[ds]["timings"]])},
    )
    from . import index

    (out / "index.html").write_text(index.render(out, manifest))
    manifest.update(size_mb=folder_mb(out), size_mb_without_parquet=folder_mb(out, skip=".parquet"))
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    print(f"report: {out / 'index.html'}  ({total:.0f} s)")
    return out / "index.html"


def folder_mb(folder: Path, skip: str | None = None) -> float:
    """The size of every file under ``folder`` (variants in subfolders included), in MB (10^6 bytes);
    ``skip``: leave out the files whose names end so (the per-prediction ``.parquet`` tables, which git
    ignores, so that the other number is what a commit of the report adds)."""
    size = sum(f.stat().st_size for f in Path(folder).rglob("*")
               if f.is_file() and not (skip and f.name.endswith(skip)))
    return round(size / 1e6, 1)


def _validation_choices(out: Path, datasets) -> dict:
    """Chapter 6's settings chosen on validation flights, per dataset and formulation, recorded in the
    manifest; from ``results/<dataset>/beyond_verdict.json`` of the datasets
    whose chapter 6 ran in this report."""
    found = {}
    for ds in datasets:
        f = out / "results" / ds / "beyond_verdict.json"
        if f.exists():
            found[ds] = json.loads(f.read_text()).get("choices", {})
    return found


def _relative(path: str) -> str:
    """A path as the manifest records it: relative to the repository when inside it (a reader's
    clone lives elsewhere), else as given; "" stays "" (the project default)."""
    if not path:
        return path
    try:
        return str(Path(path).resolve().relative_to(paths.PROJECT_ROOT))
    except ValueError:
        return str(path)


def paper_chapters(params: dict | None) -> tuple:
    """The chapters a run executes: all of them, or -- for a normalisation variant -- only those the
    normalisation changes (01-05); chapters 6 and 7 do not depend on it."""
    variant = (params or {}).get("normalisation", "train") != "train"
    return NOTEBOOKS[:5] if variant else NOTEBOOKS


def _dirty() -> bool:
    try:
        # the report's own outputs do not count: regenerating them is what a run does
        r = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
                            ":(exclude)reports", ":(exclude)data"], cwd=paths.PROJECT_ROOT,
                           capture_output=True, text=True, check=True)
        return bool(r.stdout.strip())
    except (OSError, subprocess.CalledProcessError):
        return False


def _kept_from(previous: dict, profile: str, params: dict | None, chapters) -> dict:
    """What a run of some chapters keeps of the report it updates (``previous``, its manifest): the other chapters'
    timings, the commit each was made at (``made``) and the validation choices -- when that report has the same
    profile and normalisation and this run leaves chapters out; else nothing."""
    same = (previous.get("profile") == profile
            and previous.get("normalisation", "train") == (params or {}).get("normalisation", "train"))
    if not previous or not same or set(chapters) >= set(NOTEBOOKS):
        return {}
    made = {ds: {c: previous.get("made", {}).get(ds, {}).get(c, previous.get("commit")) for c in t}
            for ds, t in previous.get("wall_s", {}).items()}
    return {"wall_s": previous.get("wall_s", {}), "made": made, "solutions_s": previous.get("solutions_s", {}),
            "validation_choices": previous.get("validation_choices", {})}


def _previous_manifest(out: Path) -> dict:
    """The manifest of the report last written in ``out`` ({} if none, or unreadable)."""
    try:
        return json.loads((out / "manifest.json").read_text())
    except (OSError, ValueError):
        return {}


def _run_parallel(profile, datasets, out, data_root, jobs, params, source, chapters, previous=None, solved=None):
    """Every dataset's chapters, the default model chapters 7 and 8 need, and the worked solutions ``solved``
    ({chapter: dataset}, :mod:`.solutions`; each after its chapter), as tasks on ``jobs`` worker
    processes (:mod:`rlstm_utils.report.schedule`), ordered by the seconds each took in ``previous`` (a
    manifest); ``jobs <= 1``: dataset after dataset in this process."""
    from . import schedule

    solved = solved or {}
    chapters_of = {ds: notebooks_for(ds, chapters) for ds in datasets}
    costs = schedule.costs_from(previous) if (previous or {}).get("profile") == profile else None
    tasks = schedule.plan(chapters_of, warm_for=("07_surveillance", "08_alerts"), costs=costs, solutions=solved)
    jobs = min(jobs, sum(1 for t in tasks.values() if not t.after))  # chains that can run side by side
    if jobs <= 1:          # one chain (one dataset, no chapter 7): in this process, with every core
        runs = {ds: run_dataset(ds, profile, out, data_root, notebooks=chapters, params=params, source=source)
                for ds in datasets}
        runs[SOLUTIONS] = {name: run_solutions(name, parameters_for(ds, profile, out, data_root, params), out)
                           for name, ds in solved.items()}
        return runs
    cmd = [sys.executable, "-m", "rlstm_utils.report.build", "--serve", "--profile", profile, "--out", str(out)]
    if data_root:
        cmd += ["--data-root", str(data_root)]
    if params:
        cmd += ["--params", json.dumps(params)]
    if source:
        cmd += ["--notebooks", str(source)]
    env = _worker_env(max(1, (os.cpu_count() or 1) // jobs))
    done = schedule.run(tasks, cmd, jobs, env)
    runs = {ds: dict(timings={n: done[ds, n]["seconds"] for n in chapters_of[ds]},
                     parameters=parameters_for(ds, profile, out, data_root, params)) for ds in datasets}
    if schedule.WARM in done:
        runs[ONCE["07_surveillance"]]["warm_s"] = done[schedule.WARM]["seconds"]
    runs[SOLUTIONS] = {name: done[SOLUTIONS, name]["seconds"] for name in solved}
    return runs


def _worker_env(threads: int) -> dict:
    """The environment of a worker: ``threads`` for the native kernels (``RLSTM_THREADS``) and, unless
    set already, for OpenMP / BLAS in torch and numpy. Without that, a chapter of tiny torch operations
    (chapter 7) spins a second OpenMP thread on the core the other worker uses and ran 2.5x slower."""
    env = {**os.environ, "RLSTM_THREADS": str(threads)}
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(name, str(threads))
    return env


def _serve(argv=None) -> int:
    """A worker of :func:`_run_parallel`: one task per line on stdin (``["dataset", "chapter"]``, or
    ``["warm", ""]``), one ``@result {...}`` line per task on stdout (``{"error": ...}`` on failure)."""
    import argparse

    from .warmkernels import warm_kernels

    p = argparse.ArgumentParser(prog="python -m rlstm_utils.report.build", description=_serve.__doc__)
    p.add_argument("--serve", action="store_true")
    for a in ("--profile", "--out", "--data-root", "--params", "--notebooks"):
        p.add_argument(a, default=None)
    args = p.parse_args(argv)
    out, params = Path(args.out), json.loads(args.params) if args.params else None
    with warm_kernels():
        return _serve_tasks(args, out, params)


def _serve_tasks(args, out: Path, params) -> int:
    from . import schedule

    for line in sys.stdin:
        dataset, name = json.loads(line)
        try:
            if dataset == SOLUTIONS:
                print(f"[solutions] {name} ...", flush=True)
                seconds = run_solutions(name, parameters_for(solutions.DATASET[name], args.profile, out,
                                                             args.data_root, params), out)
                print(f"[solutions] {name} done in {seconds:.1f} s", flush=True)
            elif (dataset, name) == schedule.WARM:
                print("[chapter 7] training or loading the default learned model ...", flush=True)
                seconds = warm_default_model()
                print(f"[chapter 7] default learned model ready in {seconds:.1f} s", flush=True)
            else:
                print(f"[{dataset}] {name} ...", flush=True)
                seconds = run_notebook(dataset, name, parameters_for(dataset, args.profile, out, args.data_root,
                                                                     params), out, args.notebooks)
                print(f"[{dataset}] {name} done in {seconds:.1f} s", flush=True)
            result = {"seconds": seconds}
        except ReportError as exc:
            result = {"error": str(exc)}
        except Exception as exc:          # noqa: BLE001  (named in the report's error)
            result = {"error": f"[{dataset}] {name or 'default model'}: {type(exc).__name__}: {exc}"}
        print(schedule.RESULT + json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(_serve())
