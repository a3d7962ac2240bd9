"""``sphbench study tolerance``: a Monte-Carlo study of the design over machining and
material tolerances, on Dask (a LocalCluster on this machine's cores, or a running cluster).

Every variant is the design with its parameters drawn from their distributions (a TOML
file; normal with a standard deviation, or uniform within +-, each with its unit). For each
it computes, from the analytical model's closed routes (no dynamics):

- the small-angle period T0 (s) and the rate against Table 1's design (s/day, + = slow);
- the circular isochronism: the rate of the circular orbit at ISO_THETA_DEG against the
  variant's own T0 (s/day; 0 for a scissors law, the paper's section 2.3);
- the isotropy defect at 1 degree (ppm, over PHI_SAMPLES directions of n).

Variants are drawn in the client from the seed before anything is sent, so a seed gives
the same rows whatever the number of workers; they go to the workers in batches. Rows are
written to Parquet (pyarrow), one a variant, with the seed, the tolerance file and whether
the study completed in the file's metadata.
"""

from __future__ import annotations

import json
import math
import time
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from sphbench.ground.errors import ConfigError
from sphbench.sim.model.flexure import PARAM_UNITS, FlexureParams

ISO_THETA_DEG = 5.0
PHI_SAMPLES = 8
HANDSHAKE_S = 5.0  # how long a scheduler has to answer Dask's handshake (s)
BATCH = 200  # variants a task: enough to keep a worker busy for about a second
OUTPUTS = ("period_s", "rate_s_per_day", "isochronism_s_per_day", "isotropy_defect_ppm")
# the default tolerances: a good workshop's (1 sigma)
DEFAULT_TOLERANCES = """\
# sphbench study tolerance: one table a parameter of the design (docs/study.md)
[L]
distribution = "normal"
sigma = "10um"
[Lp]
distribution = "normal"
sigma = "10um"
[r]
distribution = "normal"
sigma = "2um"
[Ly]
distribution = "normal"
sigma = "10um"
[Lz]
distribution = "normal"
sigma = "10um"
[E]
distribution = "normal"
sigma = "2GPa"
[mass]
distribution = "uniform"
pm = "5g"
"""


@dataclass(frozen=True)
class Tolerance:
    """One parameter's distribution: ``kind`` normal (``width`` the standard deviation)
    or uniform (``width`` the half-width), in SI units of the parameter."""

    name: str
    kind: str
    width: float


@dataclass
class StudyResult:
    rows: object  # pandas DataFrame, one row a variant, in variant order
    seed: int
    n: int
    complete: bool
    wall_s: float
    workers: int
    tolerances: list[Tolerance] = field(default_factory=list)

    @property
    def per_second_per_core(self) -> float:
        return len(self.rows) / self.wall_s / max(self.workers, 1) if self.wall_s > 0 else math.nan


def parse_tolerances(text: str, source: str = "the tolerance file") -> list[Tolerance]:
    """The tolerances of a TOML text; ConfigError naming the bad entry."""
    from sphbench.ground.units import parse_quantity

    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not TOML ({exc})") from None
    known = {f.name for f in fields(FlexureParams)} - {"gx", "gy", "gz", "g"}
    out = []
    for name, spec in data.items():
        if name not in known:
            raise ConfigError(f"{source}: [{name}] is no parameter of the design; known: "
                              + ", ".join(sorted(known)))
        if not isinstance(spec, dict):
            raise ConfigError(f"{source}: [{name}] must be a table (distribution, sigma or pm)")
        kind = spec.get("distribution", "normal")
        key = {"normal": "sigma", "uniform": "pm"}.get(kind)
        if key is None:
            raise ConfigError(f"{source}: [{name}] distribution {kind!r}: use normal or uniform")
        if key not in spec:
            raise ConfigError(f"{source}: [{name}] needs {key} (with its unit, e.g. \"10um\")")
        value = spec[key]
        if isinstance(value, bool) or not isinstance(value, int | float | str):
            raise ConfigError(f"{source}: [{name}] {key} = {json.dumps(value, default=str)}: give "
                              f"a width with its unit, e.g. \"10um\"")
        width = (float(value) if isinstance(value, int | float) else
                 parse_quantity(name, str(value), PARAM_UNITS[name]))
        if not (width > 0 and math.isfinite(width)):
            raise ConfigError(f"{source}: [{name}] {key} must be a positive width")
        out.append(Tolerance(name, kind, width))
    if not out:
        raise ConfigError(f"{source}: no tolerance given")
    return out


def draw(tolerances: list[Tolerance], base: FlexureParams, n: int, seed: int) -> dict[str, np.ndarray]:
    """The parameters of ``n`` variants (SI), drawn from ``seed`` in the client: one stream
    per parameter, in the file's order."""
    rng = np.random.default_rng(seed)
    out = {}
    for t in tolerances:
        nominal = getattr(base, t.name)
        z = rng.standard_normal(n) if t.kind == "normal" else rng.uniform(-1.0, 1.0, n)
        out[t.name] = nominal + t.width * z
        if np.any(out[t.name] <= 0):
            # a length, modulus or mass at or below zero is no design: say so, not a math error
            key = "sigma" if t.kind == "normal" else "pm"
            raise ConfigError(f"tolerances: [{t.name}] {key} {t.width:g} (SI) draws variants at or "
                              f"below zero (nominal {nominal:g}); give a width well below the "
                              "nominal value")
    return out


def variant_outputs(p: FlexureParams, t_ref: float) -> tuple[float, float, float, float]:
    """(T0 s, rate against t_ref s/day, circular isochronism s/day, isotropy ppm) of one
    design, from the closed routes of the model."""
    from sphbench.ground.quantities import daily_rate
    from sphbench.sim.model.laws import DesignLaw
    from sphbench.sim.model.orbits import circular_period
    from sphbench.sim.model.positions import normalized_n

    law = DesignLaw(p)
    k0 = law.small_angle_stiffness
    t0 = 2.0 * np.pi * math.sqrt(p.I / k0)
    t_iso = float(circular_period(law, p.I, np.radians([ISO_THETA_DEG]))[0])
    theta = math.radians(1.0)
    phis = 2 * np.pi * np.arange(PHI_SAMPLES) / PHI_SAMPLES
    k = normalized_n(p, theta, phis)
    return (t0, float(daily_rate(t0, t_ref)), float(daily_rate(t_iso, t0)),
            float(1e6 * (k.max() - k.min()) / k.min()))


def run_batch(start: int, values: dict[str, list[float]], base: dict, t_ref: float) -> dict:
    """One task: the outputs of the variants ``start``, ``start + 1``, ... (values: one list
    per drawn parameter). Runs on a worker: it takes and returns plain data."""
    p0 = FlexureParams(**base)
    names = list(values)
    count = len(values[names[0]]) if names else 0
    out = {"variant": list(range(start, start + count))}
    for name in OUTPUTS:
        out[name] = []
    for j in range(count):
        p = replace(p0, **{name: float(values[name][j]) for name in names})
        for name, v in zip(OUTPUTS, variant_outputs(p, t_ref)):
            out[name].append(v)
    return out


def _reachable(scheduler: str) -> None:
    """ConfigError at once for a scheduler address that is not host:port over TCP, or where
    nothing listens (a refused connection is an answer: Dask's client would retry it until
    its timeout)."""
    import socket
    from urllib.parse import urlsplit

    text = scheduler if "://" in scheduler else f"tcp://{scheduler}"
    try:
        parts = urlsplit(text)
        scheme, host, port = parts.scheme, parts.hostname, parts.port
    except ValueError:  # a port that is no number, or out of range
        scheme = host = port = None
    if scheme not in ("tcp", "tls") or not host or port is None:
        raise ConfigError(f"--scheduler {scheduler}: not a scheduler address; give "
                          "tcp://HOST:PORT (what `dask scheduler` prints)")
    try:
        socket.create_connection((host, port), timeout=3.0).close()
    except OSError as exc:
        raise ConfigError(f"--scheduler {scheduler}: no Dask scheduler answers there "
                          f"({exc.strerror or exc}); start one with `dask scheduler`") from None
    # something listens: Dask's own handshake, bounded (another service, an HTTP server,
    # accepts the connection and never answers it; Dask's client would wait past its timeout)
    import asyncio

    from distributed.comm import connect

    async def handshake() -> None:
        comm = await asyncio.wait_for(connect(text, timeout=HANDSHAKE_S), HANDSHAKE_S + 2)
        await comm.close()

    try:
        asyncio.run(handshake())
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(f"--scheduler {scheduler}: something listens there but it is not a "
                          f"Dask scheduler (no handshake: {type(exc).__name__}); give the "
                          "address `dask scheduler` prints") from None


def _client(scheduler: str | None, workers: int | None):
    from distributed import Client, LocalCluster

    if scheduler:
        _reachable(scheduler)
        try:
            return Client(scheduler, timeout="10s"), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError(f"--scheduler {scheduler}: no Dask scheduler answers there "
                              f"({exc}); start one with `dask scheduler`") from None
    import os

    n = workers or os.cpu_count() or 1
    # the dashboard on any free port: a taken 8787 (another cluster) would only warn
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=":0", worker_dashboard_address=None,
                           silence_logs=50)
    return Client(cluster), cluster


def run_study(tolerances: list[Tolerance], n: int, seed: int = 0,
              base: FlexureParams | None = None, scheduler: str | None = None,
              workers: int | None = None, batch: int = BATCH, progress=None,
              stop=None) -> StudyResult:
    """The study: draw, send in batches, gather (``progress(done, total)`` after each
    batch; ``stop()`` True ends it early, keeping the rows computed)."""
    import pandas as pd
    from distributed import as_completed

    if not n >= 1:
        raise ConfigError(f"--n {n}: must be at least 1")
    base = base or FlexureParams()
    t_ref = 2 * np.pi * math.sqrt(base.I / _stiffness(base))
    drawn = draw(tolerances, base, n, seed)
    client, cluster = _client(scheduler, workers)
    t_start = time.monotonic()
    parts, complete = [], True
    try:
        base_dict = {f.name: getattr(base, f.name) for f in fields(FlexureParams)}
        futures = [client.submit(run_batch, s, {k: v[s:s + batch].tolist() for k, v in drawn.items()},
                                 base_dict, t_ref, pure=False)
                   for s in range(0, n, batch)]
        nworkers = len(client.scheduler_info().get("workers", {})) or 1
        done = 0
        try:
            for fut in as_completed(futures):
                part = fut.result()
                parts.append(part)
                done += len(part["variant"])
                if progress is not None:
                    progress(done, n)
                if stop is not None and stop():
                    complete = False
                    break
        except KeyboardInterrupt:
            complete = False
        if not complete:
            client.cancel(futures)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    wall = time.monotonic() - t_start
    rows = pd.concat([pd.DataFrame(p) for p in parts], ignore_index=True) if parts else pd.DataFrame()
    if len(rows):
        rows = rows.sort_values("variant").reset_index(drop=True)
        for name, v in drawn.items():
            rows.insert(len(rows.columns) - len(OUTPUTS), name, v[rows["variant"].to_numpy()])
    return StudyResult(rows, seed, n, complete and len(rows) == n, wall, nworkers, tolerances)


def _stiffness(p: FlexureParams) -> float:
    from sphbench.sim.model.laws import DesignLaw

    return DesignLaw(p).small_angle_stiffness


def write_parquet(result: StudyResult, path: Path, tolerance_text: str) -> None:
    """The rows as Parquet, the study's seed, tolerances and completeness in its metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(result.rows, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta.update({b"sphbench.studies.tolerance": json.dumps({
        "seed": result.seed, "n": result.n, "complete": result.complete,
        "tolerances": tolerance_text, "outputs": list(OUTPUTS),
        "iso_theta_deg": ISO_THETA_DEG}).encode()})
    try:
        pq.write_table(table.replace_schema_metadata(meta), path)
    except OSError as exc:
        raise ConfigError(f"-o {path}: cannot write ({exc})") from None


def sensitivities(result: StudyResult) -> dict[str, list[dict]]:
    """For each output, each tolerance's share: the least-squares slope of the output on
    the parameter, as the change for one width (a sigma, or a uniform's half-width) and for
    one standard deviation of the draws, and its share of the variance the linear model
    explains, largest first."""
    rows = result.rows
    out = {}
    names = [t.name for t in result.tolerances]
    if len(rows) < len(names) + 2:
        return {}
    x = np.column_stack([(rows[t.name] - rows[t.name].mean()) / t.width for t in result.tolerances])
    a = np.column_stack([x, np.ones(len(rows))])
    for name in OUTPUTS:
        y = rows[name].to_numpy()
        coef, *_ = np.linalg.lstsq(a, y, rcond=None)
        per_sigma = coef[:-1] * np.array([np.std(x[:, j]) for j in range(len(names))])
        contrib = per_sigma**2
        total = contrib.sum() or 1.0
        order = np.argsort(-contrib)
        out[name] = [{"parameter": names[j], "per_width": float(coef[j]),
                      "per_sigma": float(per_sigma[j]),
                      "share": float(contrib[j] / total)} for j in order]
    return out


def summary(result: StudyResult) -> dict:
    rows = result.rows
    pct = {}
    for name in OUTPUTS:
        if len(rows):
            v = rows[name].to_numpy()
            pct[name] = {"mean": float(v.mean()), "std": float(v.std()),
                         **{f"p{q}": float(np.percentile(v, q)) for q in (5, 50, 95)}}
    return {"variants": int(len(rows)), "requested": result.n, "complete": result.complete,
            "seed": result.seed, "wall_s": result.wall_s, "workers": result.workers,
            "variants_per_second_per_core": result.per_second_per_core,
            "outputs": pct, "sensitivities": sensitivities(result),
            "tolerances": [{"parameter": t.name, "distribution": t.kind, "width": t.width,
                            "unit": PARAM_UNITS[t.name]} for t in result.tolerances]}


def format_summary(s: dict) -> str:
    units = {"period_s": "s", "rate_s_per_day": "s/day", "isochronism_s_per_day": "s/day",
             "isotropy_defect_ppm": "ppm"}
    lines = [f"tolerance study: {s['variants']} of {s['requested']} variants"
             + ("" if s["complete"] else " (stopped early: the rows computed are kept)")
             + f", seed {s['seed']}, {s['wall_s']:.1f} s on {s['workers']} worker(s): "
             f"{s['variants_per_second_per_core']:.1f} variants/s per core",
             "  output                     mean          std           5 %           50 %          95 %"]
    for name, p in s["outputs"].items():
        lines.append(f"  {name:<24} {p['mean']:+.6g}  {p['std']:.4g}  {p['p5']:+.6g}  "
                     f"{p['p50']:+.6g}  {p['p95']:+.6g}  ({units[name]})")
    for name, rows in s["sensitivities"].items():
        top = ", ".join(f"{r['parameter']} {100 * r['share']:.0f} % ({r['per_sigma']:+.3g} a "
                        "standard deviation)" for r in rows[:3])
        lines.append(f"  {name} is dominated by: {top}")
    return "\n".join(lines)


OUTPUT_TITLES = {"period_s": "small-angle period T0 (s)",
                 "rate_s_per_day": "rate against the design (s/day, + = slow)",
                 "isochronism_s_per_day": f"circular isochronism at {ISO_THETA_DEG:g}° (s/day)",
                 "isotropy_defect_ppm": "isotropy defect at 1° (ppm)"}
_SCALED = {"m": (1e6, "µm"), "Pa": (1e-9, "GPa"), "kg": (1e3, "g")}


def _tolerance_label(name: str, tol: Tolerance | None) -> str:
    """A tornado bar's label: the parameter, its unit and its tolerance (``L, σ 10 µm``)."""
    if tol is None:
        return name
    scale, unit = _SCALED.get(PARAM_UNITS.get(name, ""), (1.0, PARAM_UNITS.get(name, "")))
    kind = "σ" if tol.kind == "normal" else "±"
    return f"{name}, {kind} {tol.width * scale:.3g} {unit}".rstrip()


def write_plots(result: StudyResult, sens: dict, directory: Path) -> list[Path]:
    """Histograms of the outputs and a tornado plot of the rate's and the isochronism's
    sensitivities."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory.mkdir(parents=True, exist_ok=True)
    files = []
    fig, axes = plt.subplots(2, 2, figsize=(9, 6.5))
    for ax, name in zip(axes.flat, OUTPUTS):
        ax.hist(result.rows[name], bins=60)
        ax.set(title=OUTPUT_TITLES[name], ylabel="variants")
    fig.set_layout_engine("constrained")
    files.append(directory / "study_histograms.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    for ax, name in zip(axes, ("rate_s_per_day", "isochronism_s_per_day")):
        rows = sens.get(name, [])[::-1]
        widths = {t.name: t for t in result.tolerances}
        ax.barh([_tolerance_label(r["parameter"], widths.get(r["parameter"])) for r in rows],
                [abs(r["per_sigma"]) for r in rows],
                color=["tab:blue" if r["per_sigma"] > 0 else "tab:orange" for r in rows])
        ax.set(xlabel="|change| per standard deviation of the parameter (s/day)",
               title=f"{OUTPUT_TITLES[name]}\n(blue: rises with the parameter, orange: falls)")
    fig.set_layout_engine("constrained")
    files.append(directory / "study_tornado.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)
    return files
