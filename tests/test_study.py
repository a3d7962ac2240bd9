"""The tolerance study on a LocalCluster of two workers: the same rows whatever the
workers, Parquet with its metadata, the sensitivities, and bad input."""

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from sphbench.ground.errors import ConfigError
from sphbench.sim.model.flexure import FlexureParams
from sphbench.studies.tolerance import (
    DEFAULT_TOLERANCES,
    parse_tolerances,
    run_study,
    sensitivities,
    variant_outputs,
    write_parquet,
)

from support.cli import run_cli


def test_a_seed_gives_the_same_rows_on_one_worker_and_on_two(tmp_path):
    tol = parse_tolerances(DEFAULT_TOLERANCES)
    two = run_study(tol, 60, seed=3, workers=2, batch=7)
    one = run_study(tol, 60, seed=3, workers=1, batch=60)
    assert two.complete and two.workers == 2
    assert two.rows.equals(one.rows)
    assert list(two.rows["variant"]) == list(range(60))
    path = tmp_path / "s.parquet"
    write_parquet(two, path, DEFAULT_TOLERANCES)
    meta = json.loads(pq.read_schema(path).metadata[b"sphbench.studies.tolerance"])
    assert meta["seed"] == 3 and meta["complete"] and "[L]" in meta["tolerances"]
    assert pq.read_table(path).num_rows == 60


def test_the_nominal_design_is_the_zero_of_the_rate_and_radius_dominates():
    p = FlexureParams()
    t_ref = 2 * np.pi * np.sqrt(p.I / 0.9145183615324665)
    t0, rate, iso, defect = variant_outputs(p, t_ref)
    assert t0 == pytest.approx(t_ref, rel=1e-9) and abs(rate) < 1e-6
    assert iso < 0 and 0 < defect < 0.01  # the design is not scissors; isotropic to ppb
    tol = parse_tolerances(DEFAULT_TOLERANCES)
    s = sensitivities(run_study(tol, 80, seed=1, workers=2))
    # the stiffness goes as r^4: 2 um on 0.5 mm is the largest share of the rate's spread
    assert s["rate_s_per_day"][0]["parameter"] == "r"


def test_bad_tolerances_are_one_line_errors(tmp_path):
    for text, words in (("[wingspan]\nsigma = 1\n", "no parameter"),
                        ("[L]\ndistribution = \"cauchy\"\nsigma = 1\n", "use normal or uniform"),
                        ("[L]\ndistribution = \"uniform\"\nsigma = \"1um\"\n", "needs pm"),
                        ("[L]\nsigma = \"-1um\"\n", "positive"),
                        ("[L]\nsigma = \"1 furlong\"\n", "not a value"),
                        ("L = [1, 2\n", "not TOML"),
                        ("[L]\nsigma = true\n", "with its unit"),
                        ("[L]\nsigma = [1, 2]\n", "with its unit"),
                        ("[L]\ndistribution = \"uniform\"\npm = \"10kg\"\n", "kg")):
        with pytest.raises(ConfigError, match=words):
            parse_tolerances(text)
    bad = tmp_path / "bad.toml"
    bad.write_text("[L]\nsigma = \"1 furlong\"\n")
    wide = tmp_path / "wide.toml"  # a metre of sigma on a 112 mm beam: negative lengths
    wide.write_text("[L]\nsigma = \"1m\"\n")
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b"[L]\nsigma = \"10\xb5m\"\n")
    for args in (["--tolerances", str(bad)], ["--n", "0"], ["--batch", "0"],
                 ["--scheduler", "tcp://127.0.0.1:1"], ["--tolerances", str(tmp_path / "no.toml")],
                 ["--tolerances", str(wide)], ["--tolerances", str(latin)],
                 ["--scheduler", "foo"], ["--scheduler", "http://127.0.0.1:9"]):
        rc, _, err = run_cli("study", "tolerance", *args, "-o", str(tmp_path / "x.parquet"))
        lines = [x for x in err.splitlines() if x.strip()]
        assert rc == 2 and len(lines) == 1 and lines[0].startswith("sphbench: error:"), (args, err)


def test_tune_nulls_the_isochronism_near_the_papers_remark():
    from sphbench.studies.design import tune

    t = tune(FlexureParams(), ["Ly", "Lz"], {"isochronism": 0.0})
    assert t["converged"] and abs(t["after"]["isochronism"]) < 1e-6
    assert t["before"]["isochronism"] < -50  # Table 1's: -54.4 s/day at 5 degrees
    ly, lz = t["parameters_after"]["Ly"], t["parameters_after"]["Lz"]
    # the paper's Remark moved the beams to Ly 90 mm, Lz 56 mm by hand
    assert 0.080 < ly < 0.095 and 0.050 < lz < 0.065
    assert set(t["sensitivity"]["isochronism"]) == {"Ly", "Lz"}
    both = tune(FlexureParams(), ["Ly", "Lz"], {"isochronism": 0.0, "period": 0.2304})
    assert both["converged"] and both["period_after_s"] == pytest.approx(0.2304, rel=1e-9)


def test_fit_recovers_the_sample_sweeps_isochronism_within_two_sigma():
    from pathlib import Path

    from sphbench.analysis.model_fit import fit_run

    f = fit_run(Path(__file__).parents[1] / "data_samples" / "sweep.h5")
    b, s = f.values["isochronism"], f.stderr["isochronism"]
    assert abs(b - f.truth["isochronism"]) < 2 * s
    assert f.dof == 3 and np.isfinite(f.chi2_dof)
    three = fit_run(Path(__file__).parents[1] / "data_samples" / "sweep.h5",
                    ["stiffness_scale", "isochronism", "coulomb_friction"])
    assert three.values["coulomb_friction"] is None  # correlated beyond 0.999: no number
    assert any("not constrained" in n for n in three.notes)


def test_tune_and_fit_refuse_nonsense_in_one_line(tmp_path):
    for args in (["design", "--tune"], ["design", "--tune", "--free", "wingspan"],
                 ["design", "--tune", "--free", "Ly", "--target", "beauty=1"],
                 ["design", "--tune", "--free", "Ly", "--target", "position:sideways=0"],
                 ["design", "--free", "Ly"], ["fit", str(tmp_path / "none.h5")],
                 ["fit", str(Path(__file__).parents[1] / "data_samples" / "chronometry-1h.h5")]):
        rc, _, err = run_cli(*args)
        lines = [x for x in err.splitlines() if x.strip()]
        assert rc != 0 and len(lines) == 1 and lines[0].startswith("sphbench: error:"), (args, err)


def test_a_study_stopped_early_keeps_the_rows_it_computed(tmp_path):
    tol = parse_tolerances(DEFAULT_TOLERANCES)
    r = run_study(tol, 100, seed=5, workers=2, batch=10, stop=lambda: True)
    assert not r.complete and 10 <= len(r.rows) < 100
    assert list(r.rows["variant"]) == sorted(r.rows["variant"])
    full = run_study(tol, 100, seed=5, workers=1, batch=100)
    kept = full.rows.set_index("variant").loc[r.rows["variant"]].reset_index()
    assert np.allclose(kept["rate_s_per_day"], r.rows["rate_s_per_day"])
    path = tmp_path / "part.parquet"
    write_parquet(r, path, DEFAULT_TOLERANCES)
    assert json.loads(pq.read_schema(path).metadata[b"sphbench.studies.tolerance"])["complete"] is False


def test_a_scheduler_address_where_another_service_listens_is_one_line_in_seconds(tmp_path):
    """An HTTP server accepts the connection and never speaks Dask: refused within the
    handshake's bound, not after the client's retries."""
    import http.server
    import threading
    import time

    class Quiet(http.server.BaseHTTPRequestHandler):
        def log_message(self, *args):  # (its request log is not what the test reads)
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        t0 = time.monotonic()
        rc, _, err = run_cli("study", "tolerance", "--n", "10", "--scheduler",
                             f"tcp://127.0.0.1:{server.server_address[1]}",
                             "-o", str(tmp_path / "x.parquet"))
        lines = [x for x in err.splitlines() if x.strip()]
        assert rc == 2 and len(lines) == 1 and "not a Dask scheduler" in lines[0], err
        assert time.monotonic() - t0 < 30
    finally:
        server.shutdown()
        server.server_close()
