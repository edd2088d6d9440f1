"""The one parameter table: defaults are the paper's section 4, bad values are refused clearly."""
import math

import pytest

from biped_sim.model.params import WalkerParams, range_text, specs


def test_defaults_are_the_papers_section_4():
    p = WalkerParams()
    assert (p.hip_mass, p.foot_mass, p.leg_length, p.gravity) == (10.0, 1.0, 1.0, 9.8)
    assert (p.strike_angle, p.impulse_gain_a, p.impulse_offset_c) == (0.4, 117.0, -5.5)


def test_every_field_has_description_unit_range():
    for s in specs():
        assert s["description"], s["name"]
        assert s["choices"] or (s["low"] is not None and s["high"] is not None), s["name"]


@pytest.mark.parametrize("field,value", [
    ("strike_angle", 0.0), ("strike_angle", -0.1), ("impulse_gain_a", 0.0),
    ("impulse_gain_a", -1.0), ("impulse_offset_c", 0.0), ("impulse_offset_c", 1.0),
    ("hip_mass", math.nan), ("leg_length", math.inf), ("x0", -math.inf), ("gravity", 0.0),
    ("plant", "quadratic"), ("torque_law", "pd"), ("hip_mass", True)])
def test_bad_value_names_field_value_and_range(field, value):
    with pytest.raises(ValueError) as exc:
        WalkerParams(**{field: value})
    msg = str(exc.value)
    assert field in msg and repr(value) in msg, msg
    assert range_text(field) in msg, msg


def test_foot_mass_must_stay_below_hip_mass():
    with pytest.raises(ValueError, match="foot_mass"):
        WalkerParams(foot_mass=10.0)


def test_from_mapping_refuses_unknown_keys_and_coerces_strings():
    with pytest.raises(ValueError, match="unknown parameter"):
        WalkerParams.from_mapping({"beta": 0.4})
    assert WalkerParams.from_mapping({"impulse_gain_a": "120"}).impulse_gain_a == 120.0
    with pytest.raises(ValueError, match="impulse_gain_a='abc'"):
        WalkerParams.from_mapping({"impulse_gain_a": "abc"})


def test_params_files_are_valid_tables():
    import pathlib

    import yaml
    from biped_sim.model.params_file import read_params_file, split_values
    files = [p for p in (pathlib.Path(__file__).resolve().parents[2] / "msg_configs").glob("*.yaml")
             if p.name != "topics.yaml"]
    assert len(files) >= 4, f"scenario params files missing: {files}"
    for path in files:
        doc = yaml.safe_load(path.read_text())
        assert "ros__parameters" in doc["/**"], f"{path.name}: not a ROS 2 params file"
        params, settings = split_values(read_params_file(str(path)))
        assert params.strike_angle == 0.4, f"{path.name}: the paper's beta"
