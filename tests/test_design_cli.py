"""`sphbench design` and `sphbench orbits` from the command line."""

import json

import pytest

from support.cli import run_cli


def run(*args):
    return run_cli(*args)


def test_design_json_has_the_documented_keys():
    rc, out, err = run("design", "--json")
    assert rc == 0, err
    j = json.loads(out)
    for key in ("stiffness_nm_per_rad", "equatorial_stiffness_nm_per_rad",
                "polar_stiffness_nm_per_rad", "frequency_hz", "period_s",
                "circular_rate_s_per_day", "torque_ratios", "isotropy_defect_ppm"):
        assert key in j
    assert j["stiffness_nm_per_rad"] == pytest.approx(
        j["equatorial_stiffness_nm_per_rad"] + j["polar_stiffness_nm_per_rad"], rel=1e-6)
    assert [r["theta_deg"] for r in j["circular_rate_s_per_day"]] == [1, 2, 5, 10]
    assert {(r["theta_deg"], r["beams"]) for r in j["torque_ratios"]} == {
        (1.0, "equatorial"), (1.0, "all"), (10.0, "equatorial"), (10.0, "all")}
    assert j["frequency_hz"] == pytest.approx(1 / j["period_s"])


def test_design_overrides_from_set_and_file(tmp_path):
    cfg = tmp_path / "d.toml"
    cfg.write_text("Ly = 0.09\nLz = 0.056\n")
    rc, out, _ = run("design", "--json", "--config", cfg)
    a = json.loads(out)
    rc, out, _ = run("design", "--json", "--set", "Ly=0.09", "--set", "Lz=0.056")
    b = json.loads(out)
    assert a["stiffness_nm_per_rad"] == b["stiffness_nm_per_rad"]
    # the paper's remark: Ly = 90 mm, Lz = L/2 is much closer to the scissors law
    assert abs(b["circular_rate_s_per_day"][3]["rate_s_per_day"]) < 10


def test_design_plots_figures_12_to_23(tmp_path):
    rc, _, err = run("design", "--plots", tmp_path / "figs")
    assert rc == 0, err
    numbers = sorted(int(p.name[3:5]) for p in (tmp_path / "figs").glob("fig*.png"))
    assert numbers == list(range(12, 24))


@pytest.mark.parametrize("law", ["linear", "scissors", "springs", "design"])
def test_orbits_json(law):
    rc, out, err = run("orbits", "--law", law, "--theta", "1,2,5,10", "--json")
    assert rc == 0, err
    rows = json.loads(out)
    assert [r["theta_deg"] for r in rows] == [1, 2, 5, 10]
    if law in ("scissors", "springs"):
        assert all(abs(r["defect"]) < 1e-12 for r in rows)
    else:
        assert all(r["rate_s_per_day"] < 0 for r in rows)


def test_every_option_help_names_its_unit_or_kind():
    for cmd in ("design", "orbits", "acquire", "analyze", "import", "export", "sim serve"):
        rc, out, _ = run(*cmd.split(), "--help")
        assert rc == 0
    rc, out, _ = run("acquire", "--help")
    words = " ".join(out.split())  # (however the help's columns wrap)
    for word in ("hours", "volts", "mA", "minutes", "real time"):
        assert word in words


def test_an_isochronous_law_prints_exact_zeros():
    rc, out, err = run("orbits", "--law", "scissors")
    assert rc == 0, err
    assert "-0.000" not in out and "e-16" not in out
    assert all(" 0 s/day" in line for line in out.splitlines()[1:])
    rc, out, _ = run("orbits", "--law", "scissors", "--json")
    assert {r["defect"] for r in json.loads(out)} == {0.0}
