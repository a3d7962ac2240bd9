"""The stability statistics, their noise identification and intervals, against Stable32's
output on PHASE.DAT, NIST SP 1065's published NBS14 values and allantools; and the honest
uncertainty of T* and of the rate trend, by Monte Carlo."""

from pathlib import Path

import allantools
import numpy as np
import pytest

from sphbench.analysis.noise import lag1_alpha
from sphbench.analysis.stability import (
    mdev,
    oadev,
    octave_factors,
    ohdev,
    stability,
    tdev,
    totdev,
)

DATA = Path(__file__).parent / "data" / "stable32"
STATS = {"oadev": "adev", "mdev": "mdev", "ohdev": "hdev", "tdev": "tdev", "totdev": "totdev"}


def stable32(name):
    """Rows (AF, tau, count, alpha, min sigma, sigma, max sigma) of a Stable32 output file."""
    return np.loadtxt(DATA / f"phase_dat_{name}_octave.txt", comments="#")


@pytest.fixture(scope="module")
def phase_dat():
    x = np.loadtxt(DATA / "PHASE.DAT", comments="#")
    assert x.size == 1001
    return x, stability(x, 1.0)


@pytest.mark.parametrize("name", sorted(STATS))
def test_each_statistic_and_its_interval_agree_with_stable32_on_phase_dat(phase_dat, name):
    _, st = phase_dat
    ref = stable32(name)
    dev = getattr(st, STATS[name])
    k = len(ref)
    assert st.m[:k].tolist() == ref[:, 0].astype(int).tolist()
    assert dev.value[:k] == pytest.approx(ref[:, 5], rel=1e-3)
    assert dev.lo[:k] == pytest.approx(ref[:, 4], rel=0.03)
    assert dev.hi[:k] == pytest.approx(ref[:, 6], rel=0.03)
    # in fact far closer: Stable32 prints five figures
    assert np.max(np.abs(dev.lo[:k] / ref[:, 4] - 1)) < 1e-3
    assert np.max(np.abs(dev.hi[:k] / ref[:, 6] - 1)) < 1e-3
    assert np.all(np.isnan(dev.value[k:]))  # no value where Stable32 gives none


def test_noise_identified_as_stable32_does_on_phase_dat(phase_dat):
    _, st = phase_dat
    ref = stable32("totdev")  # the longest list of taus
    assert st.alpha[:len(ref)].tolist() == ref[:, 3].tolist()  # white FM at every tau


def nbs14_phase():
    """NIST SP 1065's NBS14 1000-point data set: the frequency series of a linear
    congruential generator, integrated to phase (tau0 = 1)."""
    n = [1234567890]
    for _ in range(999):
        n.append((16807 * n[-1]) % 2147483647)
    y = np.array(n, dtype=float) / 2147483647
    return np.concatenate([[0.0], np.cumsum(y)])


# NIST SP 1065 (Riley 2008), table 31: the 1000-point NBS14 set at tau = 1, 10, 100
NBS14 = {
    oadev: [2.922319e-01, 9.159953e-02, 3.241343e-02],
    mdev: [2.922319e-01, 6.172376e-02, 2.170921e-02],
    ohdev: [2.943883e-01, 9.581083e-02, 3.237638e-02],
    tdev: [1.687202e-01, 3.563623e-01, 1.253382e+00],
    totdev: [2.922319e-01, 9.134743e-02, 3.406530e-02],
}


@pytest.mark.parametrize("f", list(NBS14), ids=lambda f: f.__name__)
def test_nbs14_published_values(f):
    x = nbs14_phase()
    got = f(x, 1.0, np.array([1, 10, 100]))
    assert got == pytest.approx(NBS14[f], rel=1e-6)


@pytest.mark.parametrize("name", sorted(STATS))
def test_every_statistic_equals_allantools_on_a_long_mixed_series(name):
    rng = np.random.default_rng(3)
    n, tau0 = 100_000, 0.2304
    x = np.cumsum(rng.standard_normal(n)) * 1e-7 + rng.standard_normal(n) * 3e-5
    ms = octave_factors(n)
    mine = getattr(stability(x, tau0, ms), STATS[name]).value
    _, ref, _, _ = getattr(allantools, name)(x, rate=1 / tau0, data_type="phase",
                                             taus=ms * tau0)
    k = len(ref)
    assert np.allclose(mine[:k], ref, rtol=1e-10, atol=0)


@pytest.mark.parametrize("alpha, make", [
    (2, lambda r, n: r.standard_normal(n)),
    (0, lambda r, n: np.cumsum(r.standard_normal(n))),
    (-2, lambda r, n: np.cumsum(np.cumsum(r.standard_normal(n)))),
])
def test_lag1_identification_of_the_basic_noises(alpha, make):
    x = make(np.random.default_rng(7), 20_000)
    found = [lag1_alpha(x, m)[0] for m in (1, 4, 16, 64)]
    assert found == [alpha] * 4


def test_intervals_widen_with_the_noise_and_keep_order(phase_dat):
    _, st = phase_dat
    for name in STATS.values():
        d = getattr(st, name)
        ok = np.isfinite(d.value)
        assert np.all(d.lo[ok] < d.value[ok]) and np.all(d.value[ok] < d.hi[ok])
        assert np.all(np.diff(d.edf[ok]) < 0)  # fewer degrees of freedom at longer tau


# ---- honest uncertainties: tests/test_calibration.py (runs of known truth) -----------


# ---- degrees of freedom: our Greenhall against allantools' --------------------------

EDF_CASES = [(a, d, m, n, mod) for a in (2, 1, 0, -1, -2) for d in (2, 3)
             for m in (1, 2, 7, 16, 40, 128, 1000) for n in (1001, 20_000, 1_000_000)
             for mod in (False, True) if a + 2 * d > 1 and n > (d + 2) * m]


@pytest.mark.parametrize("alpha, d, m, n, modified", EDF_CASES)
def test_greenhall_edf_equals_allantools(alpha, d, m, n, modified):
    from allantools.ci import edf_greenhall

    from sphbench.analysis import edf

    try:
        ref = edf_greenhall(alpha, d, m, n, overlapping=True, modified=modified)
    except NotImplementedError:
        with pytest.raises(ValueError):
            edf.greenhall(alpha, d, m, n, overlapping=True, modified=modified)
        return
    assert edf.greenhall(alpha, d, m, n, overlapping=True, modified=modified) == \
        pytest.approx(ref, rel=1e-12)


def test_b1_and_total_edf_equal_allantools():
    from allantools.ci import b1_theory, edf_simple, edf_totdev, rn_theory

    from sphbench.analysis import edf

    for n in (3, 7, 15, 31, 200):
        for mu in (-2, -1, 0, 1, 2):
            assert edf.b1_expected(n, mu) == pytest.approx(b1_theory(n, mu), rel=1e-12)
    for m in (2, 8, 64):
        assert edf.rn_expected(m, 2) == pytest.approx(rn_theory(m, 0))
        assert edf.rn_expected(m, 1) == pytest.approx(rn_theory(m, -1))
    for alpha in (2, 1, 0, -1, -2):
        for m in (1, 4, 100):
            assert edf.total(1001, m, alpha) == pytest.approx(edf_totdev(1001, m, alpha))
            assert edf.simple(1001, m, alpha) == pytest.approx(edf_simple(1001, m, alpha))


# ---- what analyze reports --------------------------------------------------------------

SAMPLES = Path(__file__).parent.parent / "data_samples"


def test_json_stability_key_lists_are_aligned_and_text_names_the_noise():
    from sphbench.analysis.pipeline import analyze_run
    from sphbench.outputs.results import clean_json, to_json
    from sphbench.outputs.summary import format_summary

    j = clean_json(to_json(analyze_run(SAMPLES / "chronometry-1h.h5", predict=False)))
    st = j["stability"]
    k = len(st["tau_s"])
    assert len(st["alpha"]) == k
    for name in ("adev", "mdev", "hdev", "tdev", "totdev"):
        assert set(st[name]) == {"value", "lo", "hi", "edf"}
        assert all(len(st[name][f]) == k for f in ("value", "lo", "hi", "edf"))
    for t, m, td in zip(st["tau_s"], st["mdev"]["value"], st["tdev"]["value"]):
        assert (m is None) == (td is None)
        if m is not None:
            assert td == pytest.approx(t * m / np.sqrt(3))
    assert st["adev"]["value"][-1] is None and st["totdev"]["value"][-1] is not None
    assert j["adev"]["adev"] == [v for v in st["adev"]["value"] if v is not None]
    assert j["period_stderr_s"] >= j["period_stderr_white_s"] > 0
    text = format_summary(j)
    assert "dominates" in text and "white residuals would give" in text


def test_a_drift_that_is_most_of_the_adev_is_labelled_a_drift_not_a_noise():
    from sphbench.analysis.stability import DRIFT_LABEL

    tau0, n = 0.23, 20_000
    rng = np.random.default_rng(3)
    t = tau0 * np.arange(n)
    white_fm = np.cumsum(2e-6 * rng.standard_normal(n))  # HDEV 1e-7 at 940 s
    st = stability(white_fm + 0.5 * 6e-9 * t**2, tau0)  # a drift: ADEV 4e-6 there
    drift = st.drift_dominated
    assert not np.any(drift[:6]) and np.all(drift[np.isfinite(st.adev.value)][-3:])
    labels = st.noise_labels
    assert all((lab == DRIFT_LABEL) == d for lab, d in zip(labels, drift))
    # no power law is taken for a drift: random-walk FM has the lowest HDEV / ADEV (0.71)
    for seed in range(6):
        walk = np.cumsum(np.cumsum(1e-8 * np.random.default_rng(seed).standard_normal(n)))
        assert not np.any(stability(walk, tau0).drift_dominated)
    assert not np.any(stability(white_fm, tau0).drift_dominated)


def test_the_summary_says_where_the_adev_is_a_drift():
    from sphbench.analysis.pipeline import analyze_run
    from sphbench.analysis.stability import DRIFT_LABEL
    from sphbench.outputs.results import clean_json, to_json
    from sphbench.outputs.summary import format_summary

    j = clean_json(to_json(analyze_run(SAMPLES / "lab-3h.h5", predict=False)))
    st = j["stability"]
    assert any(st["drift_dominated"]) and len(st["noise_label"]) == len(st["tau_s"])
    text = format_summary(j)
    assert DRIFT_LABEL in text and "read the HDEV" in text
    assert "beneath a frequency drift" in j["noise"]["dominant_at_longest_tau"]


def test_sweep_points_carry_their_own_honest_period_uncertainty():
    from sphbench.analysis.pipeline import analyze_run
    from sphbench.outputs.results import to_json

    j = to_json(analyze_run(SAMPLES / "sweep.h5", predict=False))
    for p in j["isochronism"]["points"]:
        assert p["period_stderr_s"] > 0 and p["period_stderr_white_s"] > 0
    assert j["period_stderr_s"] >= j["period_stderr_white_s"]  # across the steps
    assert any("across the drive steps" in n for n in j["notes"])
