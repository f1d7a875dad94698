"""Parameter schema and validation (clear errors naming parameter, value, range)."""
import math

import pytest

from hfv_control.sim.scenarios import SCENARIOS, run_parameters
from hfv_control.core.specs import SCHEMA
from hfv_plant.schema import ParameterError, ParamSpec, Schema, flatten, load_params_file, parse_assignment, \
    parse_value

SPECS = list(SCHEMA)


def check_message(exc, spec, value):
    msg = str(exc.value)
    assert f"'{spec.name}'" in msg
    assert repr(value) in msg
    assert spec.allowed() in msg
    assert "\n" not in msg


def test_schema_is_complete_for_the_issue():
    # the --set names the tools document
    for name in ("theta_c_deg", "alpha_c_deg", "q_c_deg_s", "delta_iy", "delta_mu_deg", "seed", "disturbance_scale",
                 "control_rate_hz", "physics_substeps", "cascade.w_theta", "cascade.w_q", "adaptive.r2",
                 "observer.phi", "observer.eps", "observer.form"):
        assert name in SCHEMA, name


def test_theta1_max_takes_a_number_for_all_three():
    p = SCHEMA.resolve({"adaptive.theta1_max": 0.25}, base=SCHEMA.defaults())
    assert p["adaptive.theta1_max"] == (0.25, 0.25, 0.25)


def test_spec_defaults_of_control_md():
    """The defaults docs/design.md states: sections 2.1-2.4 (gains), 3 (rate, substeps, filter), 4."""
    d = SCHEMA.defaults()
    assert d["cascade.w_theta"] == 2.0 and d["cascade.w_q"] == 20.0
    assert d["literal.k"] == (40.0, 0.6, 40.0)
    assert d["adaptive.r1"] == (0.5, 0.5, 0.5) and d["adaptive.r2"] == 20.0 and d["adaptive.q0"] == 10.0
    assert (d["adaptive.theta2_min"], d["adaptive.theta2_max"], d["adaptive.theta1_max"]) == (0.5, 2.0, (1.0,) * 3)
    # the paper's law: no leakage; hedging on, which changes nothing behind its ideal actuator
    assert d["adaptive.sigma"] == 0.0 and d["adaptive.emod"] == 0.0 and d["adaptive.hedging"] is True
    assert d["observer.phi"] == (2.0, 2.0, 2.0) and d["observer.eps"] == 0.01
    assert d["observer.form"] == "standard" and d["observer.switching"] == "tanh"
    assert d["cascade.dhat_dot_tau_steps"] == 2.0
    assert d["control_rate_hz"] == 1000.0 and d["physics_substeps"] == 2
    assert d["metrics.band_pct"] == 2.0 and d["metrics.ess_window_s"] == 2.0
    assert d["delta_iy"] == 0.2 and d["delta_mu_deg"] == 2.0 and d["theta_c_deg"] == 3.27


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.name)
def test_every_default_validates(spec):
    v = spec.validate(spec.default)
    if spec.type.endswith("_array"):
        assert v == tuple(spec.default)
    else:
        assert v == spec.default
    want_type = {"double": float, "integer": int, "string": str, "bool": bool,
                 "double_array": tuple, "string_array": tuple}[spec.type]
    assert type(v) is want_type
    assert spec.validate(v) == v  # idempotent
    assert spec.description and spec.allowed()


def bad_type_value(spec):
    return {"double": "fast", "integer": "many", "string": 3, "bool": 1, "double_array": "1,2,3",
            "string_array": 5}[spec.type]


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.name)
def test_wrong_type_is_rejected(spec):
    value = bad_type_value(spec)
    with pytest.raises(ParameterError) as e:
        spec.validate(value)
    check_message(e, spec, value)
    assert "wrong type" in str(e.value)


NUMERIC = [s for s in SPECS if s.type in ("double", "integer")]


@pytest.mark.parametrize("spec", NUMERIC, ids=lambda s: s.name)
def test_out_of_range_and_non_finite(spec):
    cases = []
    if spec.low is not None:
        cases.append(spec.low - 1.0 if spec.type == "double" else int(spec.low) - 1)
        if spec.low_open:
            cases.append(spec.low if spec.type == "double" else int(spec.low))
    if spec.high is not None:
        cases.append(spec.high + 1.0 if spec.type == "double" else int(spec.high) + 1)
        if spec.high_open:
            cases.append(spec.high)
    if spec.type == "double":
        cases += [math.nan, math.inf, -math.inf]
    else:
        cases.append(1.5)
    assert cases
    for value in cases:
        with pytest.raises(ParameterError) as e:
            spec.validate(value)
        check_message(e, spec, value)
    # the bounds themselves are accepted unless open
    for bound, is_open in ((spec.low, spec.low_open), (spec.high, spec.high_open)):
        if bound is not None and not is_open and abs(bound) < 2 ** 62:
            assert spec.validate(int(bound) if spec.type == "integer" else float(bound)) == bound


CHOICES = [s for s in SPECS if s.choices]


@pytest.mark.parametrize("spec", CHOICES, ids=lambda s: s.name)
def test_unknown_choice(spec):
    value = "bogus" if spec.type == "string" else ("bogus",)
    with pytest.raises(ParameterError) as e:
        spec.validate(value)
    check_message(e, spec, value)
    for c in spec.choices:
        assert c in str(e.value)
        assert spec.validate(c if spec.type == "string" else [c]) in (c, (c,))


ARRAYS = [s for s in SPECS if s.type == "double_array" and s.length]


@pytest.mark.parametrize("spec", ARRAYS, ids=lambda s: s.name)
def test_wrong_array_length_and_bad_elements(spec):
    for value in ([1.0] * (spec.length - 1), [1.0] * (spec.length + 1)):
        with pytest.raises(ParameterError) as e:
            spec.validate(value)
        check_message(e, spec, value)
        assert f"needs {spec.length} values" in str(e.value)
    value = [1.0] * (spec.length - 1) + [math.nan]
    with pytest.raises(ParameterError) as e:
        spec.validate(value)
    check_message(e, spec, value)
    if spec.low is not None:
        value = [spec.low - 1.0] * spec.length
        with pytest.raises(ParameterError):
            spec.validate(value)


@pytest.mark.parametrize("name,value,allowed", [
    ("vehicle.mass_kg", 0.0, "> 0"),
    ("vehicle.mass_kg", -9295.44, "> 0"),
    ("observer.eps", 0.0, "> 0 and <= 10"),
    ("observer.eps", -0.01, "> 0 and <= 10"),
    ("delta_mu_deg", 5.5, ">= -5 and <= 5"),
    ("delta_mu_deg", -6, ">= -5 and <= 5"),
    ("delta_iy", 0.95, ">= 0 and <= 0.9"),
    ("delta_iy", -0.1, ">= 0 and <= 0.9"),
    ("cascade.w_theta", 0.0, "> 0"),
    ("observer.phi", [2.0, 0.0, 2.0], "> 0"),
    ("seed", -1, ">= 0"),
    ("law", "pid", "nominal, adaptive, hybrid, paper_literal"),
])
def test_issue_examples_through_run_parameters(name, value, allowed):
    with pytest.raises(ParameterError) as e:
        run_parameters("paper_harsh", sets={name: value})
    msg = str(e.value)
    assert f"'{name}'" in msg and repr(value) in msg and allowed in msg


def test_valid_overrides_are_converted():
    p = run_parameters("paper_ideal", sets={"seed": 3.0, "cascade.w_theta": 3, "observer.phi": 1.5,
                                             "metrics.channels": ["theta", "mu"]})
    assert p["seed"] == 3 and type(p["seed"]) is int
    assert p["cascade.w_theta"] == 3.0 and type(p["cascade.w_theta"]) is float
    assert p["observer.phi"] == (1.5, 1.5, 1.5)  # a scalar fills every channel
    assert p["metrics.channels"] == ("theta", "mu")
    assert p["delta_iy"] == 0.0 and p["disturbance.profile"] == "none"  # from paper_ideal.yaml


def test_unknown_parameter():
    with pytest.raises(ParameterError, match="unknown parameter 'cascade.w_phi'"):
        run_parameters("paper_harsh", sets={"cascade.w_phi": 1.0})
    with pytest.raises(ParameterError) as e:
        SCHEMA["nope"]
    assert "'nope'" in str(e.value)
    assert SCHEMA.resolve({"nope": 1}, ignore_unknown=True) == SCHEMA.defaults()


def test_unknown_scenario():
    assert set(SCENARIOS) == {"paper_harsh", "paper_ideal", "paper_command", "paper_realistic"}
    with pytest.raises(ParameterError) as e:
        run_parameters("paper_nice")
    assert "'paper_nice'" in str(e.value) and "paper_harsh" in str(e.value)


def test_duplicate_declaration_and_bad_default():
    spec = ParamSpec("a", "double", 1.0)
    with pytest.raises(AssertionError):
        Schema.of([spec, spec])
    with pytest.raises(ParameterError):
        Schema.of([ParamSpec("b", "double", -1.0, low=0.0)])


def test_parse_assignment_and_value():
    assert parse_assignment("cascade.w_theta=3") == ("cascade.w_theta", 3)
    assert parse_assignment(" observer.phi = [1, 2.5, 3] ") == ("observer.phi", [1, 2.5, 3])
    assert parse_assignment("observer.form=paper") == ("observer.form", "paper")
    assert parse_assignment("disturbance.enabled=false") == ("disturbance.enabled", False)
    assert parse_value("0.5") == 0.5 and parse_value("-2") == -2
    for bad in ("cascade.w_theta", "=3", ""):
        with pytest.raises(ParameterError):
            parse_assignment(bad)


def test_exponent_without_dot_is_a_number():
    assert parse_value("1e-3") == 0.001
    assert parse_value("2e3") == 2000.0
    assert run_parameters("paper_ideal", sets=[parse_assignment("observer.eps=1e-3")])["observer.eps"] == 0.001


def test_params_file_exponent_like_ros(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("/**:\n  ros__parameters:\n    observer:\n      eps: 1e-3\n")
    assert load_params_file(str(f)) == {"observer.eps": 0.001}


def test_huge_integer_is_a_parameter_error():
    with pytest.raises(ParameterError):
        SCHEMA["cascade.w_theta"].validate(10 ** 400)


def test_flatten():
    assert flatten({"a": {"b": 1, "c": {"d": [1, 2]}}, "e": "x"}) == {"a.b": 1, "a.c.d": [1, 2], "e": "x"}


def test_load_params_file_layout(tmp_path):
    f = tmp_path / "run.yaml"
    f.write_text("/**:\n  ros__parameters:\n    cascade:\n      w_theta: 3.0\n    seed: 4\n"
                 "controller:\n  ros__parameters:\n    cascade:\n      w_q: 25.0\n"
                 "plant:\n  ros__parameters:\n    delta_iy: 0.1\n")
    assert load_params_file(str(f)) == {"cascade.w_theta": 3.0, "seed": 4, "cascade.w_q": 25.0, "delta_iy": 0.1}
    assert load_params_file(str(f), node_names=["controller"]) == {"cascade.w_theta": 3.0, "seed": 4,
                                                                   "cascade.w_q": 25.0}
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert load_params_file(str(empty)) == {}


def test_precedence_defaults_scenario_file_set(tmp_path):
    f = tmp_path / "over.yaml"
    f.write_text("/**:\n  ros__parameters:\n    delta_iy: 0.3\n    cascade:\n      w_theta: 3.0\n")
    p = run_parameters("paper_ideal", params_files=[str(f)], sets={"cascade.w_theta": 4.0})
    assert p["delta_iy"] == 0.3          # file beats the scenario's 0.0
    assert p["cascade.w_theta"] == 4.0   # --set beats the file
    assert p["delta_mu_deg"] == 0.0      # scenario beats the default 2.0
    assert p["cascade.w_q"] == 20.0      # default


@pytest.mark.parametrize("text,why", [
    ("/**:\n  ros__parameters:\n    seed: [1, 2\n", "not valid YAML"),
    ("/**:\n  parameters:\n    seed: 1\n", "ros__parameters"),
    ("/**:\n  ros__parameters: 5\n", "ros__parameters"),
    ("- 1\n- 2\n", "top level"),
])
def test_malformed_params_file(tmp_path, text, why):
    f = tmp_path / "broken_file.yaml"
    f.write_text(text)
    with pytest.raises(ParameterError) as e:
        load_params_file(str(f))
    assert "broken_file.yaml" in str(e.value) and why in str(e.value)
    with pytest.raises(ParameterError):
        run_parameters("paper_harsh", params_files=[str(f)])


def test_missing_params_file_and_bad_values_in_a_file(tmp_path):
    with pytest.raises(ParameterError, match="no_such.yaml"):
        load_params_file(str(tmp_path / "no_such.yaml"))
    f = tmp_path / "bad.yaml"
    f.write_text("/**:\n  ros__parameters:\n    vehicle:\n      mass_kg: -1.0\n")
    with pytest.raises(ParameterError, match="vehicle.mass_kg"):
        run_parameters("paper_harsh", params_files=[str(f)])
