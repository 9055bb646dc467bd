"""What the report shows a reader: the HTML export's outputs, Fig. 4's labels, the split map's regions."""
import matplotlib.pyplot as plt  # headless: conftest.py sets MPLBACKEND=Agg
import nbformat
import numpy as np
import pandas as pd

from rlstm_utils.report import build, plots

BAR = "\rpretrain lstm:  54%|█████▎    | 21600/40200 [00:10<00:08, 2158.26it/s]"


def _cell(*outputs):
    nb = nbformat.v4.new_notebook()
    nb.cells.append(nbformat.v4.new_code_cell("x", outputs=list(outputs)))
    return nb


def _stream(text, name="stdout"):
    return nbformat.v4.new_output("stream", name=name, text=text)


def test_the_export_drops_progress_bars_and_the_blocks_they_leave_empty():
    nb = _cell(_stream("\rRLSTM online:   0%|          | 0/100 [00:00<?, ?it/s]"), _stream(BAR), _stream("\n"),
               _stream("750 copies, 100 steps\n"),
               nbformat.v4.new_output("execute_result", data={"text/plain": "table", "text/html": "<table/>"}))
    out = build.tidy_outputs(nb).cells[0].outputs
    assert [o.output_type for o in out] == ["stream", "execute_result"]
    assert out[0].text == "750 copies, 100 steps\n"
    assert len(nb.cells[0].outputs) == 5                          # the notebook itself keeps everything


def test_a_cell_with_only_bars_has_no_output_left():
    nb = _cell(_stream(BAR, "stderr"), _stream("\n", "stderr"), _stream("   7it [00:01,  4.10it/s]\n"),
               nbformat.v4.new_output("display_data", data={"text/plain": ""}),
               nbformat.v4.new_output("display_data", data={"application/vnd.jupyter.widget-view+json": {},
                                                            "text/plain": "  3%|▎ | 3/100 [00:01<00:30, 3.2it/s]"}))
    assert build.tidy_outputs(nb).cells[0].outputs == []


def test_ordinary_text_and_warnings_stay_unless_stderr_is_dropped():
    text = "50%|half| is not a bar\nline one\n\nline three\n"
    nb = _cell(_stream(text), _stream("UserWarning: careful\n", "stderr"))
    out = build.tidy_outputs(nb).cells[0].outputs
    assert [o.text for o in out] == [text, "UserWarning: careful\n"]
    assert [o.name for o in build.tidy_outputs(nb, stderr=False).cells[0].outputs] == ["stdout"]


def test_fig4_labels_sit_above_every_dot_and_whisker():
    summary = pd.DataFrame(dict(model=["rlstm", "lstm", "cv"], mean=[670.0, 24_667.0, 61.2],
                                ci_low=[530.0, 12_000.0, 61.2], ci_high=[810.0, 37_000.0, 61.2]))
    per_repeat = pd.DataFrame(dict(model=["rlstm"] * 3 + ["lstm"] * 3 + ["cv"],
                                   repeat=[0, 1, 2, 0, 1, 2, 0],
                                   err=[450.0, 700.0, 980.0, 9_000.0, 20_000.0, 66_000.0, 61.2]))
    fig = plots.fig4(summary, per_repeat)
    ax = fig.axes[0]
    labels = {t.get_text(): t.xy[1] for t in ax.texts}
    assert labels == {"670.0": 980.0, "24,667": 66_000.0, "61.2": 61.2}     # the top of each column
    assert ax.get_ylim()[1] > 66_000.0
    plt.close(fig)


def _track(tid, lat, lon, n=30):
    return pd.DataFrame(dict(traj_id=tid, flight_id=tid, t=np.arange(n) * 2.0,
                             lat=lat + np.arange(n) * 1e-4, lon=lon, alt=100.0))


def test_far_apart_regions_get_a_panel_each():
    df = pd.concat([_track("p1", 48.8, 2.3), _track("p2", 49.0, 2.5), _track("z1", 47.4, 8.9),
                    _track("t1", 43.6, 1.4)], ignore_index=True)
    assert plots.regions(df) == [["p1", "p2"], ["z1"], ["t1"]]
    split = pd.DataFrame(dict(traj_id=["p1", "p2", "z1", "t1"], extended_test=[False, True, True, False]))
    fig = plots.region_maps(df, split, title="x")
    assert len([a for a in fig.axes if a.get_visible()]) == 3
    assert "(1 held out)" in fig.axes[1].get_title()
    plt.close(fig)
    one = plots.region_maps(df[df.traj_id.str.startswith("p")])
    assert len(one.axes) == 1
    plt.close(one)


def test_figures_are_described_by_their_section():
    html = ('<h2 id="a">Fig. 4: error per horizon<a class="anchor-link" href="#a">\u00b6</a></h2>'
            f'<p>text</p><img src="x.png" alt="{build.NO_ALT}"><img src="y.png">'
            '<h3>Diagram</h3><img src="d.svg" alt="the system of Fig. 1">')
    out = build.describe_images(html)
    assert out.count('alt="Figure: Fig. 4: error per horizon"') == 2
    assert 'alt="the system of Fig. 1"' in out and build.NO_ALT not in out
    assert build.describe_images("<p>no images</p>") == "<p>no images</p>"


def test_the_html_export_describes_figures_without_nbconverts_warning(tmp_path, caplog):
    fig, ax = plt.subplots()
    ax.plot([0, 1])
    path = tmp_path / "fig.png"
    fig.savefig(path)
    plt.close(fig)
    import base64
    png = base64.b64encode(path.read_bytes()).decode()
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_markdown_cell("## Fig. 4: error per horizon"),
                nbformat.v4.new_code_cell("fig", outputs=[nbformat.v4.new_output(
                    "display_data", data={"image/png": png, "text/plain": "<Figure>"})])]
    nbformat.write(nb, tmp_path / "ch.ipynb")
    with caplog.at_level("WARNING"):
        build._convert(tmp_path / "ch.ipynb")
    for suffix in (".html", ".nocode.html"):
        assert 'alt="Figure: Fig. 4: error per horizon"' in (tmp_path / f"ch{suffix}").read_text()
    assert "Alternative text is missing" not in caplog.text
