"""A self-contained HTML report a lab would file: the run's metadata, the results as tables,
the plots (embedded as data URIs), the notes and the configuration. One file, no assets."""

from __future__ import annotations

import base64
import html
import json
import tempfile
from pathlib import Path

from sphbench import __version__
from sphbench.ground.errors import RunFileError
from sphbench.outputs.plots import write_plots

STYLE = """
body { font-family: system-ui, sans-serif; max-width: 64em; margin: 2em auto; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.15em; border-bottom: 1px solid #ccc; margin-top: 1.6em; }
table { border-collapse: collapse; margin: .4em 0; font-size: .92em; }
th, td { border-bottom: 1px solid #e4e4e4; padding: .2em .8em; text-align: left; }
td.n { text-align: right; font-variant-numeric: tabular-nums; }
pre { background: #f4f4f4; padding: .8em; overflow-x: auto; font-size: .85em; }
figure { margin: 1em 0; } img { max-width: 100%; } figcaption { color: #555; font-size: .9em; }
.note { background: #fff7e0; padding: .3em .6em; margin: .2em 0; }
"""


def _e(v) -> str:
    return html.escape("" if v is None else str(v))


def _rows(pairs) -> str:
    return "".join(f"<tr><th>{_e(k)}</th><td>{_e(v)}</td></tr>" for k, v in pairs)


def _num(v, fmt: str, scale: float = 1.0) -> str:
    return "n/a" if v is None else format(v * scale, fmt)


def metadata(attrs: dict) -> list[tuple[str, str]]:
    """What the run file says of where, when and with what it was recorded."""
    desc = attrs.get("description")
    try:
        desc = json.loads(desc) if isinstance(desc, str) and desc else desc
    except ValueError:
        pass
    rows = [("start (UTC)", attrs.get("start_utc")), ("end (UTC)", attrs.get("stop_utc")),
            ("status", attrs.get("status")), ("ended because", attrs.get("end_reason"))]
    if isinstance(desc, dict):
        rows += [(f"bench: {k}", v) for k, v in desc.items()]
    rows += [("source", attrs.get("keithley_identity")),
             ("source resource", attrs.get("keithley_resource")),
             ("counter port", attrs.get("counter_port")),
             ("counter firmware", attrs.get("firmware_version")),
             ("counter protocol", attrs.get("protocol_version")),
             ("reference", attrs.get("reference")),
             ("recorded by", f"sphbench {attrs.get('sphbench_version', '?')}"),
             ("reported by", f"sphbench {__version__}"),
             ("simulated", "yes" if attrs.get("simulated") else "no")]
    if attrs.get("simulated"):
        rows += [("simulator seed", attrs.get("sim_seed")), ("simulator speed", attrs.get("sim_speed")),
                 ("injected faults", attrs.get("sim_faults") or "none")]
    if attrs.get("imported_from"):
        rows.append(("imported from", attrs.get("imported_from")))
    return [(k, v) for k, v in rows if v not in (None, "")]


def _timebase_text(d: dict) -> str:
    """The seconds of every figure: the GPS PPS's (SI), or the DS3231's with its bound."""
    tb = d.get("timebase") or {}
    if tb.get("source") != "gps-pps":
        return (f"the DS3231 alone, no 1 PPS reference: every rate is relative to it, within "
                f"its datasheet's ±{_num(tb.get('systematic_ppm'), 'g')} ppm "
                f"(±{_num(tb.get('systematic_s_per_day'), '.2f')} s/day), a systematic not in "
                "the uncertainties")
    return (f"GPS 1 PPS (reference seconds): the counter {_num(tb['offset_ppm'], '+.4f')} ± "
            f"{_num(tb['offset_stderr_ppm'], '.4f')} ppm, drift "
            f"{_num(tb['drift_ppm_per_day'], '+.4f')} ± "
            f"{_num(tb['drift_stderr_ppm_per_day'], '.4f')} ppm/day; {tb['edges']} edges, "
            f"{tb['missing_edges']} missing (largest gap {_num(tb['largest_gap_s'], '.0f')} s), "
            f"{tb['glitches']} glitch(es); T* in counter seconds "
            f"{_num(d.get('period_counter_s'), '.7f', 1e3)} ms")


def results(d: dict) -> list[tuple[str, str]]:
    rows = [("passages", f"{d['events']} ({d['fitted']} fitted, {d['missed']} missed, "
                         f"{d['rejected']} rejected)"),
            ("pieces", f"{d['pieces']} ({d['resets']} resets, {d['long_gaps']} long gaps)"),
            ("fitted time", f"{_num(d['duration_s'], '.4f', 1 / 3600)} h"),
            ("time base", _timebase_text(d)),
            ("best-fit period T*", f"{_num(d['period_s'], '.7f', 1e3)} ms "
                                   f"± {_num(d['period_stderr_s'], '.2f', 1e9)} ns"),
            ("frequency", f"{_num(d['frequency_hz'], '.7f')} Hz"),
            ("time error e_i", f"{_num(d['error_s_per_day']['min'], '+.3f')} to "
                               f"{_num(d['error_s_per_day']['max'], '+.3f')} s/day"),
            ("rate trend", f"{_num(d['rate_trend_s_per_day_per_day'], '+.4f')} ± "
                           f"{_num(d['rate_trend_stderr'], '.4f')} s/day per day")]
    nz = d.get("noise")
    rows.append(("uncertainties", nz["period"]["basis"] + "; " + nz["rate_trend"]["basis"]
                 if nz else "white residuals assumed (too few passages for a noise model)"))
    out = d.get("outliers") or {}
    if out.get("count"):
        rows.append(("outliers", f"{out['count']} passage(s) displaced beyond "
                                 f"{out['sigma']:g} robust sigma, left out of the fits: "
                     + ", ".join(f"cycle {o['cycle']} of piece {o['piece'] + 1} "
                                 f"({o['displacement_s'] * 1e3:+.3f} ms)"
                                 for o in out["list"][:10])))
    tp = d.get("temperature")
    if tp and tp.get("readings"):
        rows.append(("lab temperature", f"{_num(tp['mean_c'], '.2f')} °C mean, "
                                        f"{_num(tp['min_c'], '.2f')} to {_num(tp['max_c'], '.2f')}"
                                        f" °C ({tp['readings']} readings, {tp['bad_readings']} "
                                        "unreadable)"))
        if tp.get("coefficient_s_per_day_per_k") is not None:
            ce = tp["corrected_error_s_per_day"]
            rows.append(("thermal coefficient",
                         f"{_num(tp['coefficient_s_per_day_per_k'], '+.3f')} ± "
                         f"{_num(tp['coefficient_stderr'], '.3f')} s/day per K "
                         f"({tp['describes']}); {tp['coefficient_basis']}"))
            if tp.get("corrected_rate_trend_s_per_day_per_day") is not None:
                rows.append(("rate trend corrected for temperature",
                             f"{_num(tp['corrected_rate_trend_s_per_day_per_day'], '+.4f')} ± "
                             f"{_num(tp['corrected_rate_trend_stderr'], '.4f')} s/day per day"))
            rows.append(("corrected to " + _num(tp["reference_c"], ".2f") + " °C",
                         f"T* {_num(tp['corrected_period_s'], '.7f', 1e3)} ms ± "
                         f"{_num(tp['corrected_period_stderr_s'], '.2f', 1e9)} ns, e_i "
                         f"{_num(ce['min'], '+.3f')} to {_num(ce['max'], '+.3f')} s/day"))
    p = d.get("periods_s")
    if p:
        rows.append(("periods T_i", f"mean {_num(p['mean'], '.5f', 1e3)} ms, std "
                                    f"{_num(p['std'], '.2f', 1e6)} us"))
    rows.append(("rates", d["rate_definition"]))
    return rows


def _table(head: list[str], body: list[list[str]]) -> str:
    h = "".join(f"<th>{_e(x)}</th>" for x in head)
    b = "".join("<tr>" + "".join(f'<td class="n">{_e(x)}</td>' for x in row) + "</tr>"
                for row in body)
    return f"<table><tr>{h}</tr>{b}</table>"


def write_report(analysis, data: dict, path: Path, plots: list[Path] | None = None) -> None:
    """The report of ``analysis`` (its JSON ``data``) as one self-contained HTML file, with
    the plots ``plots`` already written of it (else drawn here)."""
    attrs = analysis.run.attrs

    def embed(files: list[Path]) -> str:
        return "\n".join(
            f'<figure><img alt="{f.stem}" src="data:image/png;base64,'
            f'{base64.b64encode(f.read_bytes()).decode()}"><figcaption>{f.stem}</figcaption>'
            "</figure>" for f in files)

    if plots is not None:
        images = embed(plots)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            images = embed(write_plots(analysis, Path(tmp)))
    parts = [f"<h1>sphbench run report</h1><p><code>{_e(data['file'])}</code></p>",
             f"<h2>Run</h2><table>{_rows(metadata(attrs))}</table>",
             f"<h2>Results</h2><table>{_rows(results(data))}</table>"]
    iso = data.get("isochronism")
    if iso:
        body = [[_num(p["current_a"], ".2f", 1e3), _num(p.get("energy_percent_e0"), "+.2f"),
                 _num(p["energy_percent"], "+.2f"),
                 f"{_num(p['rate_s_per_day'], '+.4f')} ± "
                 f"{_num(p.get('rate_stderr_s_per_day'), '.4f')}",
                 f"{_num(p['period_s'], '.7f', 1e3)} ± {_num(p['period_stderr_s'], '.2f', 1e9)}",
                 _num(p["period_stderr_white_s"], ".2f", 1e9),
                 str(p["events"]), "yes" if p["nominal"] else "",
                 "yes" if p["compliance"] else ""] for p in iso["points"]]

        def scaled(fit):
            flag, between = (iso.get(f"slope{fit}_stderr_scaled"),
                             iso.get(f"between_point{fit}_s_per_day"))
            return (" (the points scatter beyond their errors: a between-point scatter of "
                    f"{_num(between, '.4f')} s/day added to each widens the slope's error)"
                    if flag else "")

        parts.append(
            "<h2>Isochronism</h2><p>slope "
            f"{_num(iso.get('slope_e0_s_per_day_per_percent'), '+.4f')} ± "
            f"{_num(iso.get('slope_e0_stderr'), '.2g')} s/day per % of 100 ΔE/E0, the "
            "maintaining torque relative to the nominal segment's (χ²/dof "
            f"{_num(iso.get('chi2_dof_e0'), '.3g')}){scaled('_e0')}; "
            f"against the paper's 100 ΔE/E: {_num(iso['slope_s_per_day_per_percent'], '+.4f')} ± "
            f"{_num(iso['slope_stderr'], '.2g')} (χ²/dof {_num(iso.get('chi2_dof'), '.3g')})"
            f"{scaled('')}. Each "
            "point's error holds its T*'s (never below its white figure), the nominal "
            "reference's and, off nominal, the headline's between-point scatter; the lines "
            "are fitted to the segments off nominal, whose rates share the reference's "
            "errors.</p>"
            + _table(["current (mA)", "ΔE/E0 (%)", "ΔE/E (%)", "rate (s/day)", "T* (ms ± ns)",
                      "white figure (ns)", "passages", "nominal", "compliance"], body))
    pos = data.get("positions")
    if pos:
        body = [[q["position"], q["class"] or "vector",
                 f"{_num(q['period_s'], '.7f', 1e3)} ± {_num(q['period_stderr_s'], '.2f', 1e9)}",
                 f"{_num(q['rate_s_per_day'], '+.3f')} ± {_num(q['rate_stderr_s_per_day'], '.3f')}",
                 _num(q.get("model_rate_s_per_day"), "+.3f"), str(q["events"])]
                for q in pos["points"]]
        big = pos.get("largest") or {}
        parts.append(
            f"<h2>Positions</h2><p>Rates against {_e(pos['reference'])}, each position's T* "
            "from its segments after the settle that follows the operator's confirmation of "
            f"the turn. Largest difference {_e(big.get('b', ''))} − {_e(big.get('a', ''))}: "
            f"{_num(big.get('difference_s_per_day'), '+.3f')} ± "
            f"{_num(big.get('stderr_s_per_day'), '.3f')} s/day.</p>"
            + _table(["position", "class", "T* (ms ± ns)", "rate (s/day)", "model (s/day)",
                      "passages"], body))
    st = data.get("stability")
    if st:
        def cell(key, k, fmt=".3e"):
            d = st[key]
            if d["value"][k] is None:
                return "n/a"
            return (f"{_num(d['value'][k], fmt)} ({_num(d['lo'][k], fmt)} – "
                    f"{_num(d['hi'][k], fmt)})")

        body = [[_num(t, ".3f"), st["noise_label"][k],
                 *(cell(key, k) for key in ("adev", "mdev", "hdev", "totdev", "tdev"))]
                for k, t in enumerate(st["tau_s"])]
        parts.append("<h2>Stability</h2><p>Each value with its 68.3 % interval (chi-square, "
                     "Greenhall's degrees of freedom for the noise identified at that tau). "
                     "TDEV in seconds, the others fractional frequency. "
                     "Where the noise reads “drift (HDEV)” a frequency drift is most of the "
                     "ADEV: read the HDEV, which is blind to it.</p>"
                     + _table(["tau (s)", "noise", "ADEV", "MDEV", "HDEV", "TOTDEV", "TDEV (s)"],
                              body))
    if data.get("events_log"):
        parts.append("<h2>Event log</h2>" + _table(
            ["kind", "count"], [[k, str(v)] for k, v in sorted(data["events_log"].items())]))
    if data.get("notes"):
        parts.append("<h2>Notes</h2>" + "".join(f'<p class="note">{_e(n)}</p>'
                                                for n in data["notes"]))
    parts.append(f"<h2>Plots</h2>{images}")
    if attrs.get("config"):
        parts.append(f"<h2>Configuration</h2><pre>{_e(attrs['config'])}</pre>")
    if attrs.get("plan"):
        parts.append(f"<h2>Drive plan</h2><pre>{_e(attrs['plan'])}</pre>")
    page = (f'<!doctype html>\n<html lang="en"><head><meta charset="utf-8">'
            f"<title>sphbench report: {_e(data['file'])}</title><style>{STYLE}</style></head>"
            f"<body>{''.join(parts)}</body></html>\n")
    try:
        Path(path).write_text(page, encoding="utf-8")
    except OSError as exc:
        raise RunFileError(f"{path}: cannot write the report ({exc})") from None
