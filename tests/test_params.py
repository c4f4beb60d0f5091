"""Parameters: defaults from the paper, validation, TOML and --set, CLI errors (exit 2)."""

import math

import pytest

from cervixmj import params, smith2013
from cervixmj.cli import main
from cervixmj.params import ParameterError, Params


def test_defaults_are_the_papers():
    p = Params()
    for name, (value, _source) in smith2013.VALUES.items():
        assert getattr(p, name) == value
    assert p.arm_traction_N == pytest.approx(1.226, abs=1e-3)  # Table 1: 1.23 N
    assert p.arm_mass_kg * p.wall_thickness_m**2 / 12 == pytest.approx(2.9e-7, rel=0.02)


def test_toml_then_set(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("wall_thickness_cm = 3\npin_gain = 10.5\n")
    p = params.load(cfg, ["pin_gain=7", "max_time_h=8"])
    assert (p.wall_thickness_cm, p.pin_gain, p.max_time_h) == (3.0, 7.0, 8.0)


@pytest.mark.parametrize("assignment,fragment", [
    ("no_such_param=1", "unknown parameter 'no_such_param'"),
    ("pin_damping=-1", "pin_damping = -1.0"),
    ("cervix_mass_kg=0", "cervix_mass_kg"),
    ("wall_thickness_cm=nan", "wall_thickness_cm = nan"),
    ("traction_total_N=inf", "traction_total_N = inf"),
    ("slide_gain=big", "must be a number"),
    ("max_time_h=true", "max_time_h = True"),
    ("traction_ramp_s=0", "traction_ramp_s = 0.0: must be in (0, 36000]"),
    ("rate_ramp_s=0", "rate_ramp_s"),
    ("timestep_s=0", "timestep_s"),
    ("pin_gain", "expected name=value"),
])
def test_bad_values_name_parameter_value_and_range(assignment, fragment):
    with pytest.raises(ParameterError) as info:
        params.load(assignments=[assignment], base=Params(max_time_h=1.0))
    assert fragment in str(info.value)
    assert "\n" not in str(info.value)


def test_malformed_toml(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("wall_thickness_cm = = 3\n")
    with pytest.raises(ParameterError, match="not valid TOML"):
        params.load(cfg)


@pytest.mark.parametrize("argv", [
    ["simulate", "--set", "pin_damping=-3"],
    ["simulate", "--set", "bogus=1"],
    ["simulate", "--config", "missing.toml"],
    ["reproduce", "--set", "slide_damping=nan"],
])
def test_cli_bad_input_exits_2_without_output(tmp_path, capsys, argv):
    out = tmp_path / "run"
    code = main([*argv, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("cervixmj: error: ") and err.count("\n") == 1
    assert "Traceback" not in err
    assert not out.exists()


def test_every_parameter_is_documented_with_range():
    rows = params.describe()
    assert {r[0] for r in rows} == set(params.FIELDS)
    for name, default, allowed, doc in rows:
        assert doc and allowed.startswith(("in ", "one of")), name
        assert not (isinstance(default, float) and math.isnan(default))
