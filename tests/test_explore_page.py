"""A widget cell run headless leaves a still, and the report's page draws it in a browser with no network.

The browser test runs when Chromium is installed; under ``RLSTM_REQUIRE_ALL=1`` (CI) a missing Chromium
fails with the package to install, never a silent pass."""
import os
import re
import shutil
import subprocess

import nbformat
import pytest
from nbclient import NotebookClient

from rlstm_utils.core import paths
from rlstm_utils.report import build

CELL = "from rlstm_utils import explore\nexplore.frames()"


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    """One cell calling a widget, executed by nbclient as papermill does, and exported as the report does."""
    root = tmp_path_factory.mktemp("page")
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(CELL)])
    NotebookClient(nb, timeout=120, kernel_name="python3",
                   resources={"metadata": {"path": str(paths.PROJECT_ROOT)}}).execute()
    target = root / "chapter" / "explore.ipynb"
    target.parent.mkdir()
    nbformat.write(nb, target)
    build._convert(target)
    (root / "static").mkdir()
    build.copy_plotly(root / "static")
    shutil.copy(build.MATHJAX, root / "static" / build.MATHJAX.name)
    return dict(nb=nb, html=target.with_suffix(".nocode.html"))


def test_a_widget_cell_run_headless_leaves_a_still(page):
    (out,) = page["nb"].cells[0].outputs
    assert out.output_type in ("display_data", "execute_result")
    assert build.PLOT_DIV in out.data["text/html"] and "Plotly.newPlot" in out.data["text/html"]
    html = page["html"].read_text()
    assert build.PLOT_DIV in html and f'src="../static/{build.PLOTLY_JS}"' in html
    assert build.WIDGET not in html and "unpkg" not in html and "cdn.jsdelivr" not in html


def _chromium():
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found is None:
        if os.environ.get("RLSTM_REQUIRE_ALL") == "1":
            pytest.fail("Chromium is required (RLSTM_REQUIRE_ALL=1): apt-get install -y chromium")
        pytest.skip("Chromium is not installed (apt-get install -y chromium)")
    return found


def test_the_report_page_draws_the_figure_in_a_browser_without_network(page, tmp_path):
    chromium = _chromium()
    cmd = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
           "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}",
           "--host-resolver-rules=MAP * ~NOTFOUND", "--proxy-server=http://127.0.0.1:9",   # networking off
           "--virtual-time-budget=15000", "--dump-dom", page["html"].as_uri()]
    dom = subprocess.run(cmd, capture_output=True, text=True, timeout=90).stdout
    assert "plotly-graph-div js-plotly-plot" in dom       # the page's div, made a plot by plotly.js ...
    assert 'class="main-svg"' in dom                      # ... and the SVG it drew into it
    assert re.search(r"<text[^>]*>local frame", dom)      # a subplot title, drawn as SVG text
