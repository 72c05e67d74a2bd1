"""Tests of the parameter declarations and validators (damper and PID)."""

from __future__ import annotations

import math
import random
from typing import Any

import numpy as np
import pytest

from flexhinge_control import damper_params, pid_params
from flexhinge_control.damper_params import DAMPER_SPECS, DamperSettings
from flexhinge_control.pid_params import PID_SPECS
from flexhinge_runtime.params import (
    ParameterError,
    ParamSpec,
    merge_against,
    validate_against,
)

FS = 2000.0
GM, FPAR = 3.2, 41.0
TABLE1 = {"ppf": (0.51, 0.12, 1.30), "rfc": (0.67, 0.09, 1.25)}


def _normalised(law: str, kbar: float, zeta: float, wbar: float) -> dict[str, Any]:
    """Build a normalised damper request."""
    return {
        "law": law,
        "parameterisation": "normalised",
        "gain_ratio": kbar,
        "zeta_c": zeta,
        "freq_ratio": wbar,
        "gm": GM,
        "omega_par_hz": FPAR,
    }


def _reject(fn: Any, *args: Any, name: str, contains: tuple[str, ...] = ()) -> str:
    """Assert ``fn(*args)`` raises ParameterError for ``name``; return the message."""
    with pytest.raises(ParameterError) as info:
        fn(*args)
    msg = str(info.value)
    assert info.value.name == name, msg
    assert name in msg
    for part in contains:
        assert part in msg, msg
    return msg


# -- the shared mechanism -----------------------------------------------------------------
def test_paramspec_type_rules() -> None:
    """Ints accepted for doubles; bool, str, None, NaN, inf rejected; int params strict."""
    spec = ParamSpec("gain", float, 1.0, "V/V", "gain", low=0.0, low_open=True)
    assert spec.check(1) == 1.0 and isinstance(spec.check(1), float)
    assert spec.check(np.float32(0.5)) == 0.5
    assert spec.check(np.int64(3)) == 3.0
    for bad in (
        True,
        np.bool_(True),
        "one",
        "nan",
        "inf",
        None,
        [1.0],
        float("nan"),
        math.inf,
        10**400,
        1j,
    ):
        with pytest.raises(ParameterError):
            spec.check(bad)
    assert spec.range_text() == "(0, inf)"
    count = ParamSpec("n", int, 3, "", "count", low=1, high=10)
    assert count.check(np.int32(4)) == 4
    for bad in (2.0, True, "3.0", "three"):
        with pytest.raises(ParameterError):
            count.check(bad)
    flag = ParamSpec("on", bool, False, "", "flag")
    assert flag.check(True) is True
    assert flag.check(np.bool_(False)) is False
    with pytest.raises(ParameterError):
        flag.check(1)
    assert spec.ros_type == "double" and count.ros_type == "integer" and flag.ros_type == "bool"
    assert "[V/V]" in spec.describe() and "(0, inf)" in spec.describe()
    with pytest.raises(ParameterError):  # a default outside the range is a declaration bug
        ParamSpec("x", float, -1.0, "", "x", low=0.0)


def test_values_as_people_type_them() -> None:
    """YAML 1.1 readings are converted once in the mechanism: 'off' read as False, '1e3' as text."""
    law = ParamSpec("law", str, "ppf", "", "law", choices=("off", "ppf", "rfc"))
    assert law.check(False) == "off"
    assert law.check(np.bool_(False)) == "off"
    _reject(law.check, True, name="law", contains=("'off', 'ppf', 'rfc'", "bool True"))
    switch = ParamSpec("switch", str, "on", "", "switch", choices=("on", "off"))
    assert switch.check(True) == "on" and switch.check(False) == "off"
    free_text = ParamSpec("label", str, "x", "", "label")
    _reject(free_text.check, False, name="label", contains=("a string",))
    gm = ParamSpec("gm", float, 1.0, "", "gain margin", low=0.0, low_open=True)
    assert gm.check("1e3") == 1000.0 and isinstance(gm.check("1e3"), float)
    assert gm.check(" 48.4 ") == 48.4
    _reject(gm.check, "-1e3", name="gm", contains=("(0, inf)", "-1000"))
    _reject(gm.check, "1e999", name="gm", contains=("finite",))
    count = ParamSpec("n", int, 3, "", "count", low=1, high=10)
    assert count.check("7") == 7
    _reject(count.check, "70", name="n", contains=("[1, 10]",))
    assert law.convert("ppf") == "ppf" and gm.convert("x") == "x"


def test_validate_against_and_merge_against() -> None:
    """Defaults filled, unknown names rejected, merge does not touch current."""
    specs = {
        "a": ParamSpec("a", float, 1.0, "", "a", low=0.0),
        "b": ParamSpec("b", str, "x", "", "b", choices=("x", "y")),
    }
    assert validate_against(specs, {}) == {"a": 1.0, "b": "x"}
    _reject(validate_against, specs, {"c": 1}, name="c", contains=("unknown",))
    _reject(validate_against, specs, {"b": "z"}, name="b", contains=("'x', 'y'",))
    current = {"a": 2.0, "b": "y"}
    assert merge_against(specs, current, {"a": 3}) == {"a": 3.0, "b": "y"}
    _reject(merge_against, specs, current, {"a": -1.0}, name="a", contains=("[0, inf)",))
    assert current == {"a": 2.0, "b": "y"}


# -- damper parameters ----------------------------------------------------------------------
def test_damper_declaration_is_complete() -> None:
    """Every declared parameter has type, default, unit field, description and a range."""
    expected = {
        "law",
        "parameterisation",
        "gain_ratio",
        "zeta_c",
        "freq_ratio",
        "gm",
        "omega_par_hz",
        "gain",
        "omega_c_hz",
        "lp_ratio",
        "omega_lp_hz",
        "output_min_v",
        "output_max_v",
        "transition_s",
        "schedule",
        "schedule_rate_per_s",
        "schedule_period_s",
    }
    assert set(DAMPER_SPECS) == expected
    for spec in DAMPER_SPECS.values():
        assert spec.description and spec.range_text()
    settings = damper_params.default_settings(FS)
    assert settings.law == "off"
    assert (settings.output_min_v, settings.output_max_v) == (-500.0, 1500.0)


@pytest.mark.parametrize("law", ["ppf", "rfc"])
def test_table1_values_accepted(law: str) -> None:
    """Thesis Table 1 (and Table 4 variations) validate; the effective law is eqs. 7-9."""
    kbar, zeta, wbar = TABLE1[law]
    s = damper_params.validate(_normalised(law, kbar, zeta, wbar), FS)
    assert s.law == law
    assert s.effective_gain == pytest.approx(kbar * GM)
    assert s.effective_omega_c_hz == pytest.approx(wbar * FPAR)
    assert s.zeta_c == zeta
    table4 = {
        "ppf": [
            (0.51, 0.12, 1.58),
            (0.51, 0.12, 1.05),
            (0.35, 0.09, 1.30),
            (0.65, 0.23, 1.30),
        ],
        "rfc": [
            (0.67, 0.09, 1.39),
            (0.67, 0.09, 1.15),
            (0.44, 0.07, 1.25),
            (0.88, 0.12, 1.25),
        ],
    }
    for row in table4[law]:
        damper_params.validate(_normalised(law, *row), FS)


def test_normalised_absolute_round_trip_through_settings() -> None:
    """The same law expressed both ways gives the same effective parameters."""
    norm = damper_params.validate(_normalised("ppf", 0.51, 0.12, 1.30), FS)
    absolute = damper_params.convert(norm, "absolute")
    assert absolute.parameterisation == "absolute"
    assert absolute.gain == pytest.approx(0.51 * GM)
    assert absolute.omega_c_hz == pytest.approx(1.30 * FPAR)
    assert (absolute.effective_gain, absolute.effective_omega_c_hz) == pytest.approx(
        (norm.effective_gain, norm.effective_omega_c_hz)
    )
    back = damper_params.convert(absolute, "normalised")
    assert back.gain_ratio == pytest.approx(0.51, rel=1e-14)
    assert back.freq_ratio == pytest.approx(1.30, rel=1e-14)
    assert back.effective_gain == pytest.approx(norm.effective_gain, rel=1e-14)
    no_gm = damper_params.merge(absolute, {"gm": 0.0})
    _reject(damper_params.convert, no_gm, "normalised", name="gm")
    _reject(damper_params.convert, norm, "relative", name="parameterisation")


def test_integer_accepted_for_double() -> None:
    """``ros2 param set ... gain 1`` sends an integer: accepted as 1.0."""
    s = damper_params.validate(
        {"parameterisation": "absolute", "law": "ppf", "gain": 1, "omega_c_hz": 53}, FS
    )
    assert s.gain == 1.0 and isinstance(s.gain, float)
    assert isinstance(s.omega_c_hz, float)


@pytest.mark.parametrize(
    ("changes", "name", "contains"),
    [
        ({"zeta_c": 1.5}, "zeta_c", ("zeta_c must be in (0, 1], got 1.5",)),
        ({"zeta_c": 0.0}, "zeta_c", ("(0, 1]",)),
        ({"gain_ratio": 1.0}, "gain_ratio", ("(0, 1)", "negative-imaginary")),
        ({"gain_ratio": 1.2}, "gain_ratio", ("(0, 1)",)),
        ({"gain_ratio": -0.1}, "gain_ratio", ("(0, 1)",)),
        ({"freq_ratio": 20.0}, "freq_ratio", ("[0.1, 10]",)),
        ({"gm": -1.0}, "gm", ("[0, inf)",)),
        ({"law": "PPF"}, "law", ("'off', 'ppf', 'rfc'",)),
        ({"law": 1}, "law", ("string",)),
        ({"parameterisation": "normalized"}, "parameterisation", ("'normalised'",)),
        ({"zeta_c": True}, "zeta_c", ("number", "bool")),
        ({"zeta_c": "0.1x"}, "zeta_c", ("number",)),
        ({"zeta_c": None}, "zeta_c", ("number",)),
        ({"zeta_c": float("nan")}, "zeta_c", ("finite",)),
        ({"output_max_v": math.inf}, "output_max_v", ("finite",)),
        ({"gian": 0.5}, "gian", ("unknown", "gain_ratio")),
        ({"output_min_v": 100.0, "output_max_v": 50.0}, "output_min_v", ("below",)),
        ({"transition_s": 2.0}, "transition_s", ("[0, 1]",)),
    ],
)
def test_damper_rejections_name_parameter_and_range(
    changes: dict[str, Any], name: str, contains: tuple[str, ...]
) -> None:
    """Out of range, wrong type, unknown, inconsistent: rejected with name and range."""
    current = damper_params.validate(_normalised("ppf", 0.51, 0.12, 1.30), FS)
    _reject(damper_params.merge, current, changes, name=name, contains=contains)
    request = {**current.as_params(), **changes}
    _reject(damper_params.validate, request, FS, name=name, contains=contains)


def test_damper_inconsistent_combinations() -> None:
    """Normalised law without gm/omega_par, wc at/above Nyquist, absolute K >= gm."""
    off = damper_params.default_settings(FS)
    _reject(damper_params.merge, off, {"law": "ppf"}, name="gm", contains=("must be set",))
    _reject(
        damper_params.merge,
        off,
        {"law": "rfc", "gm": 2.0},
        name="omega_par_hz",
        contains=("must be set",),
    )
    ok = damper_params.merge(off, {"law": "ppf", "gm": 2.0, "omega_par_hz": 41.0})
    _reject(
        damper_params.merge,
        ok,
        {"omega_par_hz": 800.0},
        name="freq_ratio",
        contains=("Nyquist", "1000"),
    )
    _reject(
        damper_params.merge,
        ok,
        {"parameterisation": "absolute", "omega_c_hz": 1000.0},
        name="omega_c_hz",
        contains=("(0, 1000)",),
    )
    _reject(
        damper_params.merge,
        ok,
        {"parameterisation": "absolute", "gain": 2.0},
        name="gain",
        contains=("below gm",),
    )
    # at a higher sample rate the same 1000 Hz is fine
    fast = damper_params.validate(
        {
            **ok.as_params(),
            "parameterisation": "absolute",
            "gain": 1.0,
            "omega_c_hz": 1000.0,
        },
        10000.0,
    )
    assert fast.effective_omega_c_hz == 1000.0
    # with the law off, an unset gm is fine (nothing runs)
    assert damper_params.merge(ok, {"law": "off", "gm": 0.0}).law == "off"


def test_rejected_merge_leaves_settings_unchanged() -> None:
    """All or nothing: a request with one bad value applies none of its changes."""
    current = damper_params.validate(_normalised("ppf", 0.51, 0.12, 1.30), FS)
    before = current.as_params()
    with pytest.raises(ParameterError):
        damper_params.merge(current, {"gain_ratio": 0.6, "zeta_c": 0.2, "freq_ratio": 99.0})
    assert current.as_params() == before
    new = damper_params.merge(current, {"gain_ratio": 0.6, "zeta_c": 0.2})
    assert (new.gain_ratio, new.zeta_c, new.freq_ratio) == (0.6, 0.2, 1.30)
    assert current.as_params() == before


def _random_value(rng: random.Random) -> Any:
    """Draw a value of a random type, valid or not."""
    kind = rng.randrange(12)
    if kind == 0:
        return rng.uniform(-5, 5)
    if kind == 1:
        return rng.uniform(0, 1.2)
    if kind == 2:
        return rng.randint(-3, 3000)
    if kind == 3:
        return rng.choice([True, False, np.bool_(True)])
    if kind == 4:
        return rng.choice(["off", "ppf", "rfc", "normalised", "absolute", "", "1.0", "PPF"])
    if kind == 5:
        return rng.choice([None, [], [0.5], {"a": 1}, (1,), b"ppf", 1j, object()])
    if kind == 6:
        return rng.choice([math.nan, math.inf, -math.inf, 10**400, -0.0, 5e-324])
    if kind == 7:
        return np.float64(rng.uniform(0, 2))
    if kind == 8:
        return np.int64(rng.randint(0, 100))
    if kind == 9:
        return rng.uniform(0.01, 0.5)
    if kind == 10:
        return rng.uniform(1, 3)
    return rng.uniform(10, 2000)


@pytest.mark.parametrize(
    ("module", "specs", "seed_settings"),
    [
        (damper_params, DAMPER_SPECS, _normalised("ppf", 0.51, 0.12, 1.30)),
        (pid_params, PID_SPECS, {}),
    ],
)
def test_random_requests_only_raise_parameter_error(
    module: Any, specs: dict[str, ParamSpec], seed_settings: dict[str, Any]
) -> None:
    """Hundreds of random requests: only ParameterError, and no change on rejection."""
    rng = random.Random(1234)
    current = module.validate(seed_settings, FS)
    names = [*specs, "gian", "", "law ", 3, None, "sample_rate_hz"]
    accepted = rejected = 0
    for _ in range(600):
        request = {rng.choice(names): _random_value(rng) for _ in range(rng.randint(1, 4))}
        before = current.as_params()
        try:
            new = module.merge(current, request)
        except ParameterError as err:
            rejected += 1
            assert err.name in str(err)
            assert current.as_params() == before
            continue
        accepted += 1
        for key, value in request.items():  # as the mechanism converts typed text ("1.0")
            assert getattr(new, key) == specs[key].convert(value)
        current = new
    assert accepted > 20 and rejected > 200


# -- PID parameters -------------------------------------------------------------------------
def test_pid_parameters() -> None:
    """Defaults valid; Nyquist, lead ordering, limits and types rejected with names."""
    s = pid_params.default_settings(FS)
    assert isinstance(s, pid_params.PidSettings)
    assert s.prewarp_hz == pytest.approx(math.sqrt(1.7 * 15.0))
    assert s.effective_antiwindup_time_s > 0
    _reject(
        pid_params.merge,
        s,
        {"rolloff_hz": 1000.0},
        name="rolloff_hz",
        contains=("Nyquist",),
    )
    _reject(
        pid_params.merge,
        s,
        {"lead_zero_hz": 20.0},
        name="lead_zero_hz",
        contains=("lead_pole_hz",),
    )
    _reject(pid_params.merge, s, {"output_min": 5.0, "output_max": -5.0}, name="output_min")
    _reject(pid_params.merge, s, {"kp": 0}, name="kp", contains=("(0, inf)",))
    _reject(pid_params.merge, s, {"kp": False}, name="kp", contains=("number",))
    _reject(pid_params.merge, s, {"integrator_hz": 0.0}, name="integrator_hz")
    assert pid_params.merge(s, {"kp": 7}).kp == 7.0


def test_settings_are_immutable() -> None:
    """Settings objects cannot be modified in place."""
    s = damper_params.default_settings(FS)
    assert isinstance(s, DamperSettings)
    with pytest.raises(AttributeError):
        s.law = "ppf"  # type: ignore[misc]
    with pytest.raises(ValueError):
        damper_params.validate({}, 0.0)
