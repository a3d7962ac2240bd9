"""The analysis as text for a person: ``sphbench analyze`` without ``--json``, read from the
documented JSON (sphbench.outputs.results), so the two can never disagree."""

from __future__ import annotations

import math


def _num(value, fmt: str, scale: float = 1.0) -> str:
    """A number for the summary, or n/a where the analysis has none (null in the JSON)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return format(value * scale, fmt)


def timebase_lines(j: dict) -> list[str]:
    """What the seconds of every figure are: the PPS's (SI) or the DS3231's."""
    tb = j.get("timebase")
    if not tb:
        return []
    if tb["source"] != "gps-pps":
        return [f"time base      the DS3231 alone (no 1 PPS reference): every rate is relative "
                f"to it, within its datasheet's +-{_num(tb['systematic_ppm'], 'g')} ppm "
                f"(+-{_num(tb['systematic_s_per_day'], '.2f')} s/day), a systematic not in the "
                "uncertainties"]
    drift = ("" if tb.get("drift_ppm_per_day") is None else
             f" (drift {_num(tb['drift_ppm_per_day'], '+.4f')} +- "
             f"{_num(tb['drift_stderr_ppm_per_day'], '.4f')} ppm/day)")
    out = [f"time base      GPS 1 PPS: the counter {_num(tb['offset_ppm'], '+.4f')} +- "
           f"{_num(tb['offset_stderr_ppm'], '.4f')} ppm{drift}, {tb['edges']} edges, "
           f"{tb['missing_edges']} missing (largest gap {_num(tb['largest_gap_s'], '.0f')} s), "
           f"{tb['glitches']} glitch(es)",
           f"               times in reference seconds; in counter seconds T* would be "
           f"{_num(j.get('period_counter_s'), '.7f', 1e3)} ms"]
    return out


def format_summary(j: dict) -> str:
    status = j.get("status") or "unknown"
    if j.get("in_progress"):
        status += " (still being recorded: as of the last flush)"
    lines = [
        f"run            {j['file']}",
        f"status         {status}",
        f"passages       {j['events']} ({j['fitted']} fitted, {j['missed']} missed, "
        f"{j['rejected']} rejected, {j['pieces']} piece(s): {j['resets']} reset(s), "
        f"{j['long_gaps']} long gap(s))",
        f"duration       {_num(j['duration_s'], '.4f', 1 / 3600)} h of fitted time",
        f"period T*      {_num(j['period_s'], '.7f', 1e3)} ms +- "
        f"{_num(j['period_stderr_s'], '.2f', 1e9)} ns   ({_num(j['frequency_hz'], '.7f')} Hz; "
        f"white residuals would give +- {_num(j.get('period_stderr_white_s'), '.2f', 1e9)} ns)",
        f"time error e_i {_num(j['error_s_per_day']['min'], '+.3f')} to "
        f"{_num(j['error_s_per_day']['max'], '+.3f')} s/day",
        f"rate trend     {_num(j['rate_trend_s_per_day_per_day'], '+.4f')} +- "
        f"{_num(j['rate_trend_stderr'], '.4f')} s/day per day (white residuals: +- "
        f"{_num(j.get('rate_trend_stderr_white'), '.4f')})",
    ]
    lines.extend(timebase_lines(j))
    out = j.get("outliers") or {}
    if out.get("count"):
        big = max(out["list"], key=lambda o: abs(o["displacement_s"]))
        lines.append(f"outliers       {out['count']} passage(s) displaced beyond "
                     f"{out['sigma']:g} robust sigma, left out of the fits (largest "
                     f"{big['displacement_s'] * 1e3:+.3f} ms, cycle {big['cycle']} of piece "
                     f"{big['piece'] + 1})")
    nz = j.get("noise")
    if nz:
        lines.append(f"uncertainty    {nz['period']['basis']}")
        lines.append(f"               {nz['rate_trend']['basis']}")
        if nz.get("dominant_at_longest_tau"):
            lines.append(f"               noise at the longest tau: {nz['dominant_at_longest_tau']}")
    else:
        lines.append("uncertainty    white residuals assumed (too few passages for a noise model)")
    if j["periods_s"]:
        p = j["periods_s"]
        lines.append(f"periods T_i    mean {_num(p['mean'], '.5f', 1e3)} ms, std "
                     f"{_num(p['std'], '.2f', 1e6)} us, {_num(p['min'], '.5f', 1e3)} to "
                     f"{_num(p['max'], '.5f', 1e3)} ms")
    tp = j.get("temperature")
    if tp and tp.get("readings"):
        lines.append(f"temperature    {_num(tp['mean_c'], '.2f')} C mean, {_num(tp['min_c'], '.2f')}"
                     f" to {_num(tp['max_c'], '.2f')} C ({tp['readings']} readings"
                     + (f", {tp['bad_readings']} unreadable" if tp["bad_readings"] else "") + ")")
        if tp.get("coefficient_s_per_day_per_k") is not None:
            model = tp.get("model_coefficient_s_per_day_per_k")
            lines.append(f"               thermal coefficient "
                         f"{_num(tp['coefficient_s_per_day_per_k'], '+.3f')} +- "
                         f"{_num(tp['coefficient_stderr'], '.3f')} s/day per K"
                         + (f" (model {model:+.3f})" if model is not None else "")
                         + f", of {tp['describes']}")
            ce = tp["corrected_error_s_per_day"]
            lines.append(f"               corrected to {_num(tp['reference_c'], '.2f')} C: T* "
                         f"{_num(tp['corrected_period_s'], '.7f', 1e3)} ms +- "
                         f"{_num(tp['corrected_period_stderr_s'], '.2f', 1e9)} ns, e_i "
                         f"{_num(ce['min'], '+.3f')} to {_num(ce['max'], '+.3f')} s/day")
            if tp.get("corrected_rate_trend_s_per_day_per_day") is not None:
                lines.append(f"               rate trend corrected for temperature "
                             f"{_num(tp['corrected_rate_trend_s_per_day_per_day'], '+.4f')} +- "
                             f"{_num(tp['corrected_rate_trend_stderr'], '.4f')} s/day per day "
                             f"(uncorrected {_num(j['rate_trend_s_per_day_per_day'], '+.4f')})")
            lines.append(f"               {tp['coefficient_basis']}")
    elif tp:
        lines.append(f"temperature    no usable reading ({tp['bad_readings']} unreadable)")
    iso = j["isochronism"]
    if iso:
        def scaled(fit):
            flag, between = (iso.get(f"slope{fit}_stderr_scaled"),
                             iso.get(f"between_point{fit}_s_per_day"))
            return (f", error widened by a between-point scatter of {_num(between, '.4f')} "
                    "s/day" if flag else "")

        lines.append(f"isochronism    slope {_num(iso.get('slope_e0_s_per_day_per_percent'), '+.4f')}"
                     f" +- {_num(iso.get('slope_e0_stderr'), '.2g')} s/day per % of 100 dE/E0 "
                     f"(maintaining torque against the nominal; chi2/dof "
                     f"{_num(iso.get('chi2_dof_e0'), '.3g')}, rms residual "
                     f"{_num(iso.get('residual_e0_rms_s_per_day'), '.4f')} s/day"
                     f"{scaled('_e0')})")
        lines.append(f"               slope {_num(iso['slope_s_per_day_per_percent'], '+.4f')} +- "
                     f"{_num(iso['slope_stderr'], '.2g')} against the paper's 100 dE/E (chi2/dof "
                     f"{_num(iso.get('chi2_dof'), '.3g')}, rms residual "
                     f"{_num(iso.get('residual_rms_s_per_day'), '.4f')} s/day"
                     f"{scaled('')})")
        model = iso.get("model") or [None] * len(iso["points"])
        for pt, m in zip(iso["points"], model):
            extra = f"   model {_num(m['rate_s_per_day'], '+8.3f')} s/day" if m else ""
            flag = " (nominal)" if pt["nominal"] else ""
            flag += " COMPLIANCE" if pt["compliance"] else ""
            lines.append(f"  {_num(pt['current_a'], '7.2f', 1e3)} mA  dE/E0 "
                         f"{_num(pt.get('energy_percent_e0'), '+7.2f')} %  dE/E "
                         f"{_num(pt['energy_percent'], '+7.2f')} %  rate "
                         f"{_num(pt['rate_s_per_day'], '+8.4f')} +- "
                         f"{_num(pt.get('rate_stderr_s_per_day'), '.4f')} s/day{extra}{flag}")
    pos = j.get("positions")
    if pos:
        lines.append(f"positions      rate against {pos['reference']} (s/day, + = slow), each "
                     "from its segments after the turn's settle:")
        for q in pos["points"]:
            m = q.get("model_rate_s_per_day")
            model = f"   model {m:+9.3f}" if m is not None else ""
            lines.append(f"  {q['position']:<10} {q['class'] or '':<10} T* "
                         f"{_num(q['period_s'], '.7f', 1e3)} ms +- "
                         f"{_num(q['period_stderr_s'], '.2f', 1e9)} ns   rate "
                         f"{_num(q['rate_s_per_day'], '+9.3f')} +- "
                         f"{_num(q['rate_stderr_s_per_day'], '.3f')}{model}")
        big = pos.get("largest")
        if big:
            lines.append(f"               largest difference {big['b']} - {big['a']}: "
                         f"{_num(big['difference_s_per_day'], '+.3f')} +- "
                         f"{_num(big['stderr_s_per_day'], '.3f')} s/day")
    st = j.get("stability")
    if st:
        lines.append("stability      tau (s)     noise           ADEV       MDEV       HDEV       "
                     "TOTDEV     TDEV (s)")
        for k, t in enumerate(st["tau_s"]):
            name = st["noise_label"][k]
            cells = "  ".join(f"{_num(st[key]['value'][k], '.3e'):>9}"
                              for key in ("adev", "mdev", "hdev", "totdev", "tdev"))
            lines.append(f"               {_num(t, '10.3f')}  {name:<14}  {cells}")
        lines.append("               (68.3 % intervals in --json, from Greenhall's edf for the "
                     "noise identified at each tau)")
        if any(st["drift_dominated"]):
            lines.append("               drift (HDEV): a frequency drift is most of the ADEV "
                         "there (HDEV, blind to it, under half of it): read the HDEV")
    if j["events_log"]:
        lines.append("event log      " + ", ".join(f"{k} {v}" for k, v in
                                                   sorted(j["events_log"].items())))
    for n in j["notes"]:
        lines.append(f"note           {n}")
    lines.append("rates: rho = 86400 (T - T0)/T, positive when the period is longer (slow)")
    return "\n".join(lines)
