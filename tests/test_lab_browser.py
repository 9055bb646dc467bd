"""The trajectory explorer live in JupyterLab, in headless Chromium: a notebook cell makes it, the time
slider moved from the keyboard moves the plotted window to the model's next window.

The lab is the project's ``jupyter lab`` as ``make lab`` starts it, so this also shows that the widget
and plotly extensions the wheels ship work without a ``jupyter lab build``. Runs when Chromium,
chromium-driver and selenium are installed; under ``RLSTM_REQUIRE_ALL=1`` (CI) a missing one fails
naming its package (``tests/labpage.py`` does the driving)."""
import os
from concurrent.futures import ThreadPoolExecutor

import labpage
import numpy as np
import pandas as pd
import pytest
from conftest import make_traj

NOTEBOOK = "explore.ipynb"
CELL = """import pandas as pd
from rlstm_utils import explore
explore.trajectory(pd.read_csv('traj.csv'), predictors=('cv',))"""
# the explorer's window trace (map) and figure title, as plotly.js holds them in the page
STATE = f"""const g = document.querySelector('{labpage.LIVE_PLOT}');
const w = g.data.find(t => t.name === 'window');
return {{x: Array.from(w.x), y: Array.from(w.y), title: g.layout.title.text,
        readout: document.querySelector('.jp-OutputArea-output .widget-slider .widget-readout').textContent}};"""


def _tools():
    found = labpage.tools()
    if isinstance(found, str):
        if os.environ.get("RLSTM_REQUIRE_ALL") == "1":
            pytest.fail(f"the JupyterLab browser test is required (RLSTM_REQUIRE_ALL=1): {found}")
        pytest.skip(found)
    return found


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    """One lab, one notebook, one kernel, one browser for the module: the cell run, the widget drawn."""
    chromium, chromedriver = _tools()
    scratch = tmp_path_factory.mktemp("lab")
    root = scratch / "root"
    root.mkdir()
    df = make_traj(n=30)
    df["lon"] += np.linspace(0, 0.002, len(df))              # moving east too: both map coordinates change
    df.to_csv(root / "traj.csv", index=False)
    labpage.notebook(root / NOTEBOOK, CELL)
    lab, driver = labpage.Lab(root, scratch), None           # the server and the browser start together
    try:
        driver = labpage.browser(chromium, chromedriver, scratch / "profile")
        lab.wait()
        lab.open_session(NOTEBOOK)                            # the kernel starts while the page loads
        with ThreadPoolExecutor(1) as pool:                   # and the reference model while the cell runs
            model = pool.submit(_model, root / "traj.csv")
            labpage.run_all(driver, lab, NOTEBOOK)
            yield dict(driver=driver, model=model.result())
    finally:
        if driver is not None:
            driver.quit()
        lab.close()


def _model(csv):
    """The explorer's model of the cell's data, as the kernel makes it."""
    from rlstm_utils.explore import explorer

    return explorer.TrajectoryModel(pd.read_csv(csv), explorer.predictors_for(("cv",)))


def test_jupyterlab_shows_the_live_widget_and_not_the_still(page):
    d = page["driver"]
    assert d.execute_script("return document.querySelectorAll('.jp-OutputArea-output .widget-slider').length") == 1
    assert d.execute_script(f"return document.querySelectorAll('{labpage.STILL}').length") == 0
    state = d.execute_script(STATE)
    first = page["model"].at(0)
    assert state["readout"] == "0" and f"t = {first['t']} " in state["title"]
    np.testing.assert_allclose(state["x"], first["window"][:, 0], rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(state["y"], first["window"][:, 1], rtol=1e-9, atol=1e-6)


def test_the_time_slider_moves_the_plotted_window(page):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    d = page["driver"]
    before = d.execute_script(STATE)
    handle = d.find_element(By.CSS_SELECTOR, ".jp-OutputArea-output .widget-slider .noUi-handle")
    handle.click()
    for _ in range(3):
        handle.send_keys(Keys.ARROW_RIGHT)
    three = page["model"].at(3)
    # the kernel redraws at 1, 2 and 3 in turn: wait for the last
    labpage.wait_for(d, STATE.replace("return {", "const s = {")
                     + f"return s.readout === '3' && Math.abs(s.x[0] - {float(three['window'][0, 0])!r}) < 1e-6;",
                     30, "the window to move to step 3")
    after = d.execute_script(STATE)
    assert f"t = {three['t']} " in after["title"] and after["title"] != before["title"]
    np.testing.assert_allclose(after["x"], three["window"][:, 0], rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(after["y"], three["window"][:, 1], rtol=1e-9, atol=1e-6)
