"""The report command end to end (quick profile), and what it does when a notebook fails."""
import json
import shutil

import nbformat
import pandas as pd
import pytest

from rlstm_utils.core import paths
from rlstm_utils.predictors import registry
from rlstm_utils.report import build, chapters

pytestmark = pytest.mark.slow      # runs notebooks or the CLI end to end (deselect: -m "not slow")

FIGS = ["fig3a_T1_trajectory", "fig3b_T1_error", "fig4_mean_error", "fig5_per_trajectory"]


def test_report_writes_index_figures_results_and_manifest(quick_report):
    out = quick_report["out"]
    index = quick_report["index"].read_text()
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["profile"] == "quick" and manifest["datasets"] == list(paths.DATASETS)
    assert manifest["packages"]["torch"].startswith("2.13")
    assert manifest["size_mb"] == pytest.approx(build.folder_mb(out), abs=0.2)     # the folder, in MB
    assert manifest["size_mb"] >= manifest["size_mb_without_parquet"] > 1.0
    for ds in paths.DATASETS:                   # chapter 6's validation choices, per formulation
        choices = manifest["validation_choices"][ds]
        assert set(choices) == {"next", "at"} and all("mixture" in c and "prior" in c for c in choices.values())
    assert (out / "static" / "mathjax-tex-svg.js").stat().st_size > 1_000_000      # equations render offline
    assert '<script src="../static/mathjax-tex-svg.js">' in (out / "uav-sim" / "03_baselines.html").read_text()
    for ds in paths.DATASETS:
        assert list(manifest["wall_s"][ds]) == list(chapters.notebooks_for(ds))
        for nb in chapters.notebooks_for(ds):
            assert (out / ds / f"{nb}.ipynb").exists() and (out / ds / f"{nb}.nocode.html").exists()
            assert f"{ds}/{nb}.nocode.html" in index
        for fig in FIGS:
            assert (out / "figures" / f"{fig}_{ds}.png").stat().st_size > 10_000
            assert f"figures/{fig}_{ds}.png" in index
        table = pd.read_csv(out / "results" / ds / "table_T1-T7.csv", index_col=0)
        assert set(registry.names(family="paper") + registry.names(family="motion")) == set(table.index)
        # the index shows the same numbers as the results table
        assert f"{table.loc['rlstm', 'J3d mean (m)']:.2f}" in index
        results = pd.concat([pd.read_parquet(out / "results" / ds / f"{n}.parquet") for n in ("frozen", "rlstm")])
        pairs = results.groupby(["model", "repeat"]).apply(lambda g: len(g), include_groups=False)
        assert pairs.nunique() == 1                     # every predictor, every repeat: same pairs
        assert results.groupby("model").repeat.nunique().loc["rlstm"] == 2


def test_the_folder_size_counts_every_file_below_in_megabytes(tmp_path):
    (tmp_path / "variant" / "results").mkdir(parents=True)
    (tmp_path / "index.html").write_bytes(b"x" * 1_250_000)
    (tmp_path / "variant" / "results" / "frozen.parquet").write_bytes(b"x" * 2_000_000)
    assert build.folder_mb(tmp_path) == 3.2 and build.folder_mb(tmp_path, skip=".parquet") == 1.2


def test_executed_notebooks_have_no_errors_and_the_sources_no_outputs(quick_report):
    for ds in paths.DATASETS:
        for nb in chapters.notebooks_for(ds):
            executed = nbformat.read(quick_report["out"] / ds / f"{nb}.ipynb", as_version=4)
            errors = [o for c in executed.cells if c.cell_type == "code" for o in c.get("outputs", [])
                      if o.get("output_type") == "error"]
            assert not errors, (ds, nb)
    for nb in chapters.NOTEBOOKS:
        source = nbformat.read(paths.NOTEBOOKS / f"{nb}.ipynb", as_version=4)
        assert all(not c.get("outputs") for c in source.cells if c.cell_type == "code"), nb
        tagged = [c for c in source.cells if "parameters" in c.metadata.get("tags", [])]
        assert len(tagged) == 1 and "profile: str" in tagged[0].source
        assert nb in chapters.ONCE or "dataset: str" in tagged[0].source


def test_notebook_01_reports_the_cleaning_and_the_split(quick_report):
    nb = nbformat.read(quick_report["out"] / "adsb-real" / "01_data_cleaning.ipynb", as_version=4)
    text = "\n".join(o.get("text", "") + o.get("data", {}).get("text/plain", "")
                     for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    assert "median broadcast interval 2.00 s" in text
    assert "frozen_position" in text and "too_short" in text
    assert "training trajectories" in text and "67" in text


@pytest.mark.heavy
def test_same_seed_same_numbers(quick_report, tmp_path):
    """Run the uav-sim chain again into another folder, as far as chapter 3 (its results, every predictor on the
    same pairs, compared): identical results. (Online RLSTM's own repeatability: tests/test_online.py.)"""
    build.run(profile="quick", datasets=["uav-sim"], out=tmp_path / "r", data_root=tmp_path / "d", jobs=1,
              chapters=chapters.NOTEBOOKS[:3])
    for name in ("frozen",):
        a = pd.read_parquet(quick_report["out"] / "results" / "uav-sim" / f"{name}.parquet")
        b = pd.read_parquet(tmp_path / "r" / "results" / "uav-sim" / f"{name}.parquet")
        pd.testing.assert_frame_equal(a, b)


def test_a_failing_notebook_stops_the_report(tmp_path, capsys):
    """``python -m rlstm_utils report`` (its ``main``, in this process: the report runs its notebooks in kernels
    of their own either way)."""
    from rlstm_utils import cli

    src = tmp_path / "notebooks"
    shutil.copytree(paths.NOTEBOOKS, src)
    nb = nbformat.read(src / "01_data_cleaning.ipynb", as_version=4)
    nb.cells.insert(4, nbformat.v4.new_code_cell("raise RuntimeError('boom: injected failure')"))
    nbformat.write(nb, src / "01_data_cleaning.ipynb")
    out = tmp_path / "reports"
    out.mkdir()
    (out / "index.html").write_text("an old, complete-looking report")
    rc = cli.main(["report", "--profile", "quick", "--dataset", "uav-sim", "--out", str(out),
                   "--data-root", str(tmp_path / "data"), "--notebooks", str(src), "--chapters", "01", "02"])
    err = capsys.readouterr().err
    assert rc == 1
    assert "01_data_cleaning failed in cell" in err and "boom: injected failure" in err
    assert not (out / "index.html").exists() and not (out / "manifest.json").exists()
    assert (out / "uav-sim" / "01_data_cleaning.ipynb").exists()        # kept for inspection
    assert not (out / "uav-sim" / "02_normalisation.ipynb").exists()    # stopped at the first failure


def test_a_normalisation_variant_runs_the_chapters_it_changes_and_the_manifest_records_relative_paths():
    assert build.paper_chapters(None) == chapters.NOTEBOOKS
    assert build.paper_chapters({"normalisation": "history"}) == chapters.NOTEBOOKS[:5]
    assert build._relative(str(paths.REPORTS / "history")) == "reports/history"
    assert build._relative("") == "" and build._relative("/elsewhere/x") == "/elsewhere/x"


def test_index_links_other_runs_of_a_dataset(tmp_path):
    from rlstm_utils.report import index

    (tmp_path / "uav-sim-300").mkdir()
    (tmp_path / "uav-sim-300" / "manifest.json").write_text(json.dumps(dict(
        datasets=["uav-sim"], commit="abcdef0123456", wall_s_total=397.1,
        parameters={"uav-sim": {"dataset": "uav-sim", "profile": "paper", "extra_test": 300}})))
    got = index._variants(tmp_path, "uav-sim")
    assert "uav-sim-300/index.html" in got and "extra_test = 300" in got and "abcdef0123" in got
    assert index._variants(tmp_path, "adsb-real") == ""


def test_index_names_the_chapter_parameters_a_run_was_given():
    from rlstm_utils.report import index

    m = dict(parameters={"uav-sim": {"dataset": "uav-sim", "profile": "paper", "extra_test": 300}})
    assert "extra_test = 300" in index._given(m)
    assert index._given(dict(parameters={"uav-sim": {"dataset": "uav-sim", "normalisation": "history"}})) == ""


def test_no_report_page_loads_anything_from_the_network(quick_report):
    pages = sorted(quick_report["out"].rglob("*.html"))
    assert len(pages) > 10
    remote = [p.name for p in pages if build.NETWORK.search(p.read_text(encoding="utf-8"))]
    assert not remote, f"pages loading a script from the network: {remote}"


def test_no_committed_report_page_loads_anything_from_the_network():
    """Every page of the committed reports works offline: no script, module or stylesheet from a CDN (nbconvert's
    template loads require.js and mermaid from one; the export drops both, `report --html-only` re-exports)."""
    pages = sorted(paths.REPORTS.rglob("*.html"))
    remote = [str(p.relative_to(paths.REPORTS)) for p in pages if build.NETWORK.search(p.read_text(encoding="utf-8"))]
    assert pages and not remote, f"pages loading from the network: {remote[:5]}"


def test_an_executed_chapter_names_no_folder_of_the_machine_that_built_it(tmp_path):
    from rlstm_utils.core import paths
    from rlstm_utils.report import build

    given = build.parameters_for("uav-sim", "quick", paths.REPORTS, paths.DATA / "history")
    assert given["reports_root"] == "../reports" and given["data_root"] == "../data/history"
    assert build.parameters_for("uav-sim", "quick", tmp_path, None)["reports_root"] == str(tmp_path)  # elsewhere
    assert paths.shown(paths.RAW / "uav-sim" / "trajectories.csv") == "data/raw/uav-sim/trajectories.csv"
    assert paths.shown(tmp_path / "x") == str(tmp_path / "x")


def test_a_run_of_some_chapters_keeps_the_others_provenance_in_the_manifest():
    """``report --chapters 07 08`` over a whole report keeps the other chapters' timings and the commit each was
    made at (``made``); over a report of another profile, or when every chapter runs, it keeps nothing."""
    previous = {"profile": "paper", "commit": "aaa", "wall_s": {"uav-sim": {"01_data_cleaning": 5.0, "08_alerts": 9.0}},
                "validation_choices": {"uav-sim": {"x": 1}}}
    kept = build._kept_from(previous, "paper", None, ("08_alerts",))
    assert kept["made"] == {"uav-sim": {"01_data_cleaning": "aaa", "08_alerts": "aaa"}}
    assert kept["wall_s"] == previous["wall_s"] and kept["validation_choices"] == {"uav-sim": {"x": 1}}
    assert build._kept_from(previous, "quick", None, ("08_alerts",)) == {}
    assert build._kept_from(previous, "paper", {"normalisation": "history"}, ("08_alerts",)) == {}
    assert build._kept_from(previous, "paper", None, chapters.NOTEBOOKS) == {}


def test_the_committed_report_names_no_folder_of_the_machine_that_built_it():
    """The executed chapters, their HTML pages and the manifests of the committed report name folders relative to
    the repository: a reader's clone is elsewhere (a report built with a data or report folder outside the clone
    records that folder as given)."""
    import re

    from rlstm_utils.core import paths

    machine = re.compile(r"(?<![\w.])/(?:work|tmp|var|home|root|Users|mnt)/[\w.-]")
    files = [p for p in paths.REPORTS.rglob("*") if p.suffix in (".ipynb", ".html") or p.name == "manifest.json"]
    found = {str(p.relative_to(paths.REPORTS)) for p in files if machine.search(p.read_text(encoding="utf-8"))}
    assert files and not found, f"absolute paths of the building machine in: {sorted(found)[:5]}"


def _noise(nb_path) -> list:
    """What a reader should not see in an executed chapter: a progress bar, a stderr stream, a warning."""
    nb = nbformat.read(nb_path, as_version=4)
    found = []
    for i, cell in enumerate(nb.cells):
        for out in cell.get("outputs", []):
            text = out.get("text", "") if out.get("output_type") == "stream" else str(out.get("data", {}))
            if out.get("name") == "stderr":
                found.append((i, "stderr", text[:80]))
            elif build.PROGRESS_BAR.search(text):                  # a bar as text, or tqdm's widget (its text/plain)
                found.append((i, "progress bar", text[:80]))
            elif "Warning:" in text:
                found.append((i, "warning", text[:80]))
    return found


def test_an_executed_chapter_shows_no_progress_bar_stderr_or_warning(quick_report):
    found = {str(p.relative_to(quick_report["out"])): _noise(p) for p in sorted(quick_report["out"].rglob("*.ipynb"))}
    assert len(found) > 10 and not any(found.values()), {k: v for k, v in found.items() if v}


def test_the_committed_executed_chapters_show_no_progress_bar_stderr_or_warning():
    """The committed executed chapters too (the report runs them with ``progress = False``); the HTML export
    would hide a bar, the ``.ipynb`` would not."""
    pages = sorted(paths.REPORTS.rglob("*.ipynb"))
    found = {str(p.relative_to(paths.REPORTS)): _noise(p) for p in pages}
    assert pages and not any(found.values()), {k: v[:2] for k, v in found.items() if v}


def test_the_noise_check_sees_a_bar_a_stderr_stream_and_a_warning(tmp_path):
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("", outputs=[
        nbformat.v4.new_output("stream", name="stdout",
                               text="\rpretrain lstm:  42%|████      | 42/100 [00:10<00:14,  4.1it/s]"),
        nbformat.v4.new_output("stream", name="stderr", text="a log line\n"),
        nbformat.v4.new_output("stream", name="stdout", text="x.py:3: UserWarning: careful\n")])])
    nbformat.write(nb, tmp_path / "n.ipynb")
    assert [kind for _, kind, _ in _noise(tmp_path / "n.ipynb")] == ["progress bar", "stderr", "warning"]
