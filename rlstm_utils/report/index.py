"""``reports/index.html``: one page with the headline tables, Figs. 3-5 and links."""
from __future__ import annotations

import html
import json
from pathlib import Path

import pandas as pd

from ..predictors import registry
from .chapters import RUN_PARAMETERS

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.45}
h1{margin-bottom:.2em} h2{border-bottom:2px solid #ddd;padding-bottom:.2em;margin-top:2em}
table{border-collapse:collapse;margin:.6em 0;font-size:.92em}
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right} th{background:#f3f3f3}
td:first-child,th:first-child{text-align:left}
.figs{display:grid;grid-template-columns:1fr 1fr;gap:1em} .figs img{width:100%;border:1px solid #eee}
.meta{color:#666;font-size:.9em} .yes{color:#1a7f37;font-weight:600} .no{color:#c62828;font-weight:600}
.note{background:#fff8e1;border-left:4px solid #f9a825;padding:.5em 1em}
"""

FIGURES = [("fig3a_T1_trajectory", "Fig. 3a — predicted trajectory of T1 (RLSTM)"),
           ("fig3b_T1_error", "Fig. 3b — average 3D error of T1 at each step"),
           ("fig4_mean_error", "Fig. 4 — mean 3D error of each predictor (T1..T7)"),
           ("fig5_per_trajectory", "Fig. 5 — mean 3D error per test trajectory"),
           ("fig_beyond_ablation", "Chapter 6 — the ablation: frame x target x formulation x frozen/online"),
           ("fig_beyond_lookahead", "Chapter 6 — error against look-ahead time")]


def _count(out: Path, ds: str, name: str) -> str:
    """`` (22 trajectories)`` for the extended set, from the per-trajectory summary; empty if unknown."""
    f = out / "results" / ds / "summary_by_trajectory.csv"
    if name != "extended" or not f.exists():
        return ""
    return f" ({pd.read_csv(f, usecols=['traj_id']).traj_id.nunique()} trajectories)"


def _wall(m: dict) -> str:
    """The run's wall time; after a run of some chapters, which ones it was (the others kept from the runs the
    manifest's ``made`` names)."""
    made = m.get("made", {})
    ran = sorted({c for chapters in made.values() for c, commit in chapters.items() if commit == m["commit"]})
    every = sorted({c for chapters in made.values() for c in chapters})
    if not made or ran == every:
        return f"total wall time {m['wall_s_total']:.0f} s"
    kept = sorted({commit[:7] for chapters in made.values() for commit in chapters.values()} - {m["commit"][:7]})
    return (f"wall time {m['wall_s_total']:.0f} s for chapters {html.escape(', '.join(c[:2] for c in ran))}, the "
            f"others made at {html.escape(', '.join(kept))}")


def _headline(out: Path, ds: str) -> str:
    parts, seen = [], None
    for name, label in (("T1-T7", "the paper's 7 test trajectories"), ("extended", "the extended test set")):
        f = out / "results" / ds / f"table_{name}.csv"
        if not f.exists():
            continue
        t = pd.read_csv(f, index_col=0)
        if seen is not None and t.equals(seen):
            parts.append("<p>The extended test set is the same 7 trajectories here (no held-out "
                         "trajectories beyond T1..T7 in this run).</p>")
            continue
        seen = t
        t = pd.DataFrame({
            "predictor": [registry.label(m) for m in t.index],
            "3D error, mean (m)": t["J3d mean (m)"].map("{:.2f}".format),
            "± std across repeats": t["std"].map("{:.2f}".format),
            "95 % CI of the mean": [f"{a:.2f} – {b:.2f}" for a, b in zip(t["95% CI low"], t["95% CI high"])],
            "median (m)": t["median"].map("{:.2f}".format),
            "MAE x / y / z (m)": [f"{a:.1f} / {b:.1f} / {c:.1f}" for a, b, c in
                                  zip(t["MAE x"], t["MAE y"], t["MAE z"])],
        })
        parts.append(f"<h3>Geodesic 3D error on {label}{_count(out, ds, name)}</h3>"
                     + t.to_html(index=False, escape=True))
    return "".join(parts)


def _claims(out: Path, ds: str) -> str:
    f = out / "results" / ds / "paper_claims.csv"
    if not f.exists():
        return ""
    c = pd.read_csv(f, keep_default_na=False)
    css = {"supported": "yes", "not supported": "no", "not testable": "na"}

    def verdict(r) -> str:      # older files have only the boolean ``supported``
        v = getattr(r, "verdict", "") or ("supported" if str(r.supported) == "True" else "not supported")
        note = getattr(r, "note", "")
        cls = css.get(v, "na")
        return (f"<td class={cls}{' style=color:#777' if cls == 'na' else ''}>{html.escape(v)}"
                + (f"<br><small>{html.escape(str(note))}</small>" if note else "") + "</td>")

    rows = "".join(
        f"<tr><td>{html.escape(r.claim)}</td><td>{html.escape(str(r.paper))}</td><td>{html.escape(str(r.ours))}</td>"
        f"{verdict(r)}</tr>"
        for r in c.itertuples())
    return ("<h3>The paper's claims against these runs</h3><table><tr><th>claim</th><th>paper</th>"
            f"<th>ours (T1..T7)</th><th>verdict</th></tr>{rows}</table>")


def _variant(out: Path, datasets) -> str:
    """Side by side with the ``history``-normalisation run in ``out/history``, when present."""
    other = out / "history"
    if not (other / "manifest.json").exists():
        return ""
    rows = []
    for ds in datasets:
        a, b = (f / "results" / ds / "table_T1-T7.csv" for f in (out, other))
        if not (a.exists() and b.exists()):
            continue
        ta, tb = pd.read_csv(a, index_col=0), pd.read_csv(b, index_col=0)
        for m in [m for m in ta.index if m in tb.index]:      # a predictor new since the other run: skipped
            rows.append(f"<tr><td>{ds}</td><td>{html.escape(registry.label(m))}</td>"
                        f"<td>{ta.loc[m, 'J3d mean (m)']:.2f} ± {ta.loc[m, 'std']:.2f}</td>"
                        f"<td>{tb.loc[m, 'J3d mean (m)']:.2f} ± {tb.loc[m, 'std']:.2f}</td></tr>")
    return ("<h2>Variant: per-trajectory normalisation from each trajectory's past</h2>"
            "<p>The paper writes μ and σ per trajectory. The main report uses training-set statistics "
            "(no leak, but one normalised unit is kilometres); the <a href='history/index.html'>history "
            "variant</a> normalises every window with the mean and std of the points received so far. "
            "Motion models do not normalise and are identical in both.</p>"
            "<table><tr><th>dataset</th><th>predictor</th><th>training-set μ, σ (m)</th>"
            f"<th>history μ, σ (m)</th></tr>{''.join(rows)}</table>")


def _beyond(out: Path, ds: str) -> str:
    """Chapter 6 side by side with the reproduction: the ablation table and the verdict."""
    f = out / "results" / ds / "table_beyond.csv"
    if not f.exists():
        return ""
    t = pd.read_csv(f)
    t = pd.DataFrame({"predictor": [registry.label(m) for m in t.model], "kind": [registry.kind(m) for m in t.model],
                      "formulation": t.formulation, "3D error, mean (m)": t["mean"].map("{:.2f}".format),
                      "± std": t["std"].map("{:.2f}".format), "repeats": t.repeats})
    verdict = out / "results" / ds / "beyond_verdict.json"
    lines = "".join(f"<li>{html.escape(x)}</li>" for x in
                    (json.loads(verdict.read_text())["lines"] if verdict.exists() else []))
    return ("<h3>Beyond the paper (chapter 6): the ablation on the extended test set</h3>"
            "<p>Formulation <i>next</i>: predict the next reports, their times unknown (the paper's); "
            "<i>at</i>: the positions at the given report times. The paper's LSTM and RLSTM are listed for "
            f"reference.</p><ul class=note>{lines}</ul>" + t.to_html(index=False, escape=True))


def _variants(out: Path, ds: str) -> str:
    """Links to the other runs of this dataset kept under ``out`` (a folder with its own manifest, e.g.
    ``uav-sim-300/``, made with ``report --param``), with the parameters that differ."""
    items = []
    for m in sorted(out.glob("*/manifest.json")):
        if m.parent.name == "history":                 # shown side by side above
            continue
        info = json.loads(m.read_text())
        if ds not in info.get("datasets", []):
            continue
        given = {k: v for k, v in info.get("parameters", {}).get(ds, {}).items()
                 if k not in RUN_PARAMETERS}
        what = ", ".join(f"{k} = {v}" for k, v in given.items()) or "the same parameters"
        items.append(f"<li><a href='{m.parent.name}/index.html'>{html.escape(m.parent.name)}</a>: "
                     f"{html.escape(what)} (commit <code>{html.escape(info.get('commit', '')[:10])}</code>, "
                     f"{info.get('wall_s_total', 0):.0f} s)</li>")
    return f"<h3>Other runs of this dataset</h3><ul>{''.join(items)}</ul>" if items else ""


def _given(manifest: dict) -> str:
    """``parameters extra_test = 300 · `` when the run was given chapter parameters (``report --param``)."""
    skip = (*RUN_PARAMETERS, "normalisation")                      # normalisation has its own place
    given = {k: v for params in manifest.get("parameters", {}).values() for k, v in params.items() if k not in skip}
    if not given:
        return ""
    return "parameters <b>" + html.escape(", ".join(f"{k} = {v}" for k, v in given.items())) + "</b> · "


def render(out: Path, manifest: dict) -> str:
    sections = []
    for ds in manifest["datasets"]:
        figs = "".join(f'<figure><img src="figures/{f}_{ds}.png" alt="{html.escape(cap)}">'
                       f"<figcaption>{html.escape(cap)}</figcaption></figure>"
                       for f, cap in FIGURES if (out / "figures" / f"{f}_{ds}.png").exists())
        links = "".join(
            f"<tr><td>{nb}</td><td><a href='{ds}/{nb}.nocode.html'>read</a></td>"
            f"<td><a href='{ds}/{nb}.html'>with code</a></td><td><a href='{ds}/{nb}.ipynb'>.ipynb</a></td>"
            f"<td>{manifest['wall_s'][ds][nb]:.1f} s</td></tr>" for nb in manifest["wall_s"][ds])
        sections.append(
            f"<h2>Dataset <code>{ds}</code></h2>{_headline(out, ds)}{_claims(out, ds)}{_beyond(out, ds)}"
            f"{_variants(out, ds)}"
            f"<div class=figs>{figs}</div><h3>Notebooks</h3><table><tr><th>chapter</th><th>without code</th>"
            f"<th>with code</th><th>notebook</th><th>wall time</th></tr>{links}</table>")
    m = manifest
    return f"""<!doctype html><html lang=en><head><meta charset=utf-8>
<title>RLSTM UAV trajectory prediction — report</title><style>{CSS}</style></head><body>
<h1>RLSTM UAV trajectory prediction — report</h1>
<p class=meta>Profile <b>{html.escape(m['profile'])}</b> · normalisation
<b>{html.escape(m.get('normalisation', 'train'))}</b> · commit <code>{html.escape(m['commit'][:10])}</code>
{'(with uncommitted changes)' if m.get('dirty') else ''} · {_given(m)}{html.escape(m['created'])} ·
{_wall(m)} on {m['machine']['cpus']} CPU cores ·
<a href="manifest.json">manifest.json</a></p>
<p>Regenerated from <i>Recurrent LSTM-based UAV Trajectory Prediction with ADS-B Information</i>:
RLSTM (an LSTM retrained on each trajectory's own history at every new ADS-B point) against
the frozen MLP, RNN, LSTM and Bi-LSTM of the paper and four motion models the paper leaves out
(constant velocity, constant acceleration, Kalman filter, IMM with turns); chapter 6 adds this
project's learned predictor (a residual network over a motion prior, in a local frame), chapter 7
the surveillance system of the paper's Fig. 1, and chapter 8 judges its alerts on encounters flown inside
UAV flight patterns. All predictors are scored on the
same (trajectory, t) pairs; networks over {html.escape(str(m['parameters'][m['datasets'][0]].get('profile')))}-profile
repeats. The headline metric is the geodesic 3D error (WGS84 East-North-Up), not the
printed eq. 4, which measures altitude only (chapter 3).</p>
{''.join(sections)}
{_solutions(out, m)}
{_variant(out, m['datasets'])}
</body></html>"""


def _solutions(out: Path, manifest: dict) -> str:
    """The executed worked solutions (:mod:`.solutions`), a row each, where the report ran them."""
    rows = "".join(
        f"<tr><td>{ch}</td><td><a href='solutions/{ch}_solutions.nocode.html'>read</a></td>"
        f"<td><a href='solutions/{ch}_solutions.html'>with code</a></td>"
        f"<td><a href='solutions/{ch}_solutions.ipynb'>.ipynb</a></td><td>{s:.1f} s</td></tr>"
        for ch, s in manifest.get("solutions_s", {}).items() if (out / "solutions" / f"{ch}_solutions.html").exists())
    if not rows:
        return ""
    return ("<h2>Worked solutions to the exercises</h2><p>Each chapter's answers, run after it on this report's data "
            "and results at its profile."
            "</p><table><tr><th>chapter</th>"
            f"<th>without code</th><th>with code</th><th>notebook</th><th>wall time</th></tr>{rows}</table>")
