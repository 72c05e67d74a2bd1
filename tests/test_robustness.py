"""The Monte Carlo robustness study of the damper settings (flexhinge_robustness).

Real dask.distributed local clusters; the tuner's numbers recomputed here independently; the
stability verdicts checked against python-control's own feedback and poles; the CLI run as a
user runs it.
"""

from __future__ import annotations

import dataclasses
import json
import socket
import subprocess
import sys
import tomllib
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.stats

from flexhinge_control.resonant import LAWS, continuous_ss
from flexhinge_plant.calibration import INPUT_NAMES, OUTPUT_NAMES, load_calibration
from flexhinge_plant.modal_model import DeflectionModel
from flexhinge_robustness.cluster import study_client
from flexhinge_robustness.perturb import draw_samples, perturbed_calibration
from flexhinge_robustness.section import robustness_section
from flexhinge_robustness.study import DAMPING_LAWS, robustness_response
from flexhinge_robustness.uncertainty import (
    UncertaintyFileError,
    default_uncertainty_path,
    load_uncertainty,
    parse_uncertainty,
)
from flexhinge_tuning import ModelSource, tune
from flexhinge_tuning.thesis import TABLE_1

ROOT = Path(__file__).resolve().parent.parent
THESIS_SETTINGS = {law: TABLE_1[law] for law in ("ppf", "rfc")}
BAD_WORDS = ("Traceback", "ERROR", "FATAL", "Exception")


def _default_doc() -> dict:
    with open(default_uncertainty_path(), "rb") as f:
        return tomllib.load(f)


def _zero_doc() -> dict:
    doc = _default_doc()
    for section in ("parasitic_frequency", "modal_damping", "piezo_coupling"):
        doc[section]["factor"] = {"distribution": "fixed", "value": 1.0}
    doc["extra_modes"]["count_max"] = 0
    doc["delay"]["added_s"] = {"distribution": "uniform", "low": 0.0, "high": 0.0}
    return doc


def _write_toml(path: Path, doc: dict) -> Path:
    """A minimal TOML writer for the uncertainty document (tables of numbers and inline
    tables), so that the tests feed the CLI a real file."""

    def value(v):
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        if isinstance(v, str):
            return json.dumps(v)
        return repr(v)

    lines = []
    for section, table in doc.items():
        lines.append(f"[{section}]")
        lines += [f"{k} = {value(v)}" for k, v in table.items()]
        lines.append("")
    path.write_text("\n".join(lines))
    return path


@pytest.fixture(scope="module")
def client2():
    with study_client(workers=2) as client:
        yield client


@pytest.fixture(scope="module")
def default_study(client2):
    """The thesis' Table 1 settings under the shipped default uncertainty, both laws."""
    return robustness_response(
        client2, "model", ("ppf", "rfc"), 60, None, seed=2026, settings=THESIS_SETTINGS
    )


# -- the uncertainty file ----------------------------------------------------------------------


def test_shipped_uncertainty_loads_and_round_trips(tmp_path):
    u = load_uncertainty()
    assert u.file == str(default_uncertainty_path())
    assert not u.is_zero
    assert u.parasitic_frequency.support == pytest.approx((0.85, 1.15))
    again = load_uncertainty(_write_toml(tmp_path / "again.toml", u.to_dict()))
    assert dataclasses.replace(again, file=u.file) == u
    assert load_uncertainty(_write_toml(tmp_path / "zero.toml", _zero_doc())).is_zero


@pytest.mark.parametrize(
    ("edit", "field", "expected"),
    [
        (("delay", "added_s", {"distribution": "uniform", "low": 0.0, "high": 0.02}),
         "delay.added_s", "allowed range [0, 0.005] s"),
        (("parasitic_frequency", "factor", {"distribution": "normal", "mean": 1.0, "std": 0.5}),
         "parasitic_frequency.factor", "allowed range (0, 3]"),
        (("modal_damping", "factor", {"distribution": "gamma", "k": 2.0}),
         "modal_damping.factor.distribution", "fixed, uniform, loguniform, normal, lognormal"),
        (("piezo_coupling", "factor", {"distribution": "uniform", "low": 1.2}),
         "piezo_coupling.factor.high", "missing"),
        (("extra_modes", "count_max", 11), "extra_modes.count_max", "integer in [0, 10]"),
        (("extra_modes", "collocated_probability", 1.5),
         "extra_modes.collocated_probability", "[0, 1]"),
        (("extra_modes", "frequency_hz", {"distribution": "loguniform", "low": 0.0, "high": 1.0}),
         "extra_modes.frequency_hz.low", "must be > 0"),
        (("delay", "typo_s", 1.0), "delay.typo_s", "unknown key (allowed: added_s)"),
    ],
)  # fmt: skip
def test_bad_uncertainty_field_is_one_line_naming_field_and_range(edit, field, expected):
    doc = _default_doc()
    section, key, value = edit
    doc[section][key] = value
    with pytest.raises(UncertaintyFileError) as err:
        parse_uncertainty(doc, "my.toml")
    message = str(err.value)
    print(message)
    assert "\n" not in message
    assert message.startswith(f"my.toml: {field}: ")
    assert expected in message


# -- perturbed plants --------------------------------------------------------------------------


def test_a_zero_sample_is_the_nominal_calibration_and_each_quantity_acts_as_documented():
    cal = load_calibration("model")
    zero = parse_uncertainty(_zero_doc(), "zero")
    samples = draw_samples(zero, len(cal.mode_names), 3, seed=1)
    assert perturbed_calibration(cal, samples, 2) == cal

    f = np.array([0.0, 30.0, 120.0, 700.0])
    nominal = DeflectionModel(cal)
    base = samples.take(0, 1)
    detuned = dataclasses.replace(base, parasitic_frequency_factor=np.array([1.1]))
    model = DeflectionModel(perturbed_calibration(cal, detuned, 0))
    assert model.parasitic_frequency_hz(5.7) == pytest.approx(
        1.1 * nominal.parasitic_frequency_hz(5.7)
    )
    # piezo coupling x2 doubles V1a -> V1b at DC (no delay effect there) and leaves the open-loop
    # F -> z1 as it was
    coupled = dataclasses.replace(
        base, piezo_coupling_factor=np.array([2.0]), added_delay_s=np.array([1e-4])
    )
    model = DeflectionModel(perturbed_calibration(cal, coupled, 0))
    i_v1a, i_v1b = INPUT_NAMES.index("V1a"), OUTPUT_NAMES.index("V1b")
    f_z1 = (OUTPUT_NAMES.index("z1"), INPUT_NAMES.index("F"))
    assert model.dc_gain(5.7)[i_v1b, i_v1a] == pytest.approx(
        2.0 * nominal.dc_gain(5.7)[i_v1b, i_v1a], rel=1e-12
    )
    assert np.all(
        model.frequency_response(5.7, f)[f_z1] == nominal.frequency_response(5.7, f)[f_z1]
    )
    delay = {ch.input: ch.delay_s for ch in model.calibration.actuators}
    assert delay["V1a"] == delay["V2a"] == pytest.approx(6e-5 + 1e-4)
    # one collocated extra mode at 900 Hz of static gain 3e-4 adds exactly that at DC
    extra = dataclasses.replace(load_uncertainty().extra_modes, count_max=1)
    with_mode = dataclasses.replace(
        draw_samples(dataclasses.replace(zero, extra_modes=extra), len(cal.mode_names), 1, 0),
        extra_mode_count=np.array([1]),
        extra_frequency_hz=np.array([[900.0]]),
        extra_static_gain=np.array([[3e-4]]),
    )
    m2 = DeflectionModel(perturbed_calibration(cal, with_mode, 0))
    dc = m2.dc_gain(2.8) - nominal.dc_gain(2.8)
    assert dc[i_v1b, i_v1a] == pytest.approx(3e-4, rel=1e-9)
    assert dc[OUTPUT_NAMES.index("V2b"), INPUT_NAMES.index("V2a")] == pytest.approx(0.49 * 3e-4)
    assert m2.frequency_response(2.8, f)[f_z1] == pytest.approx(
        nominal.frequency_response(2.8, f)[f_z1], rel=1e-12
    )


def test_the_study_covers_every_damping_law_of_the_one_definition():
    assert DAMPING_LAWS == tuple(law for law in LAWS if law != "off")
    assert {"ppf", "rfc"} <= set(DAMPING_LAWS)


# -- the study ---------------------------------------------------------------------------------


def test_same_seed_same_numbers_on_1_and_2_workers(client2):
    kwargs = dict(seed=11, deflections=(8.5,), settings=THESIS_SETTINGS, samples_per_task=2)
    two = robustness_response(client2, "model", ("ppf", "rfc"), 7, None, **kwargs)
    with study_client(workers=1) as client1:
        one = robustness_response(client1, "model", ("ppf", "rfc"), 7, None, **kwargs)
    assert (one.n_workers, two.n_workers) == (1, 2)
    for name in ("stable", "max_pole_real", "peak_reduction_db", "h2_reduction", "inv_ms",
                 "peak_open_db", "h2_open", "omega_par_hz"):  # fmt: skip
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name), err_msg=name)
    assert one.samples.to_dict() == two.samples.to_dict()
    other = robustness_response(client2, "model", ("ppf",), 7, None, **{**kwargs, "seed": 12})
    assert not np.array_equal(
        other.samples.piezo_coupling_factor, one.samples.piezo_coupling_factor
    )


def test_zero_uncertainty_reproduces_the_tuner_exactly(client2, tmp_path):
    zero = load_uncertainty(_write_toml(tmp_path / "zero.toml", _zero_doc()))
    result = robustness_response(client2, "model", ("ppf", "rfc"), 3, zero, seed=5, grid=7)
    source = ModelSource("model")  # the tuner on its own, in this process
    for law in ("ppf", "rfc"):
        tuned = tune(source, law, grid=7)
        k = result.law_index(law)
        assert result.settings[k].normalised == tuned.optimum
        for j, e in enumerate(tuned.evaluations):
            print(f"{law} {e.deflection_deg} deg: peak -{e.peak_reduction_db:.3f} dB, "
                  f"H2 -{100 * e.h2_reduction:.3f} %, stable {e.stable}")  # fmt: skip
            assert e.deflection_deg == result.deflections_deg[j]
            assert np.all(result.stable[k, :, j] == e.stable)
            assert np.all(result.peak_reduction_db[k, :, j] == e.peak_reduction_db)
            assert np.all(result.h2_reduction[k, :, j] == e.h2_reduction)
            assert np.all(result.inv_ms[k, :, j] == e.inv_ms["a"])
            assert np.all(result.peak_open_db[:, j] == e.peak_open_db)


def _control_closed_loop_poles(model, law_ss, deg):
    """Both dampers (``law_ss``: V_b -> V_a, sign folded in) closed around the full 5x4 plant
    with python-control's own feedback."""
    plant = model.state_space(deg)
    dampers = control.append(law_ss, law_ss)  # [V1b, V2b] -> [V1a, V2a]
    pick_y = np.zeros((2, len(OUTPUT_NAMES)))
    pick_y[0, OUTPUT_NAMES.index("V1b")] = pick_y[1, OUTPUT_NAMES.index("V2b")] = 1.0
    put_u = np.zeros((len(INPUT_NAMES), 2))
    put_u[INPUT_NAMES.index("V1a"), 0] = put_u[INPUT_NAMES.index("V2a"), 1] = 1.0
    controller = control.ss(dampers.A, dampers.B @ pick_y, put_u @ dampers.C,
                            put_u @ dampers.D @ pick_y)  # fmt: skip
    return control.feedback(plant, controller, sign=+1).poles()


def test_stability_verdicts_agree_with_python_control(default_study):
    r = default_study
    cal = load_calibration("model")
    k = r.law_index("rfc")
    unstable = np.nonzero(~r.stable[k].all(axis=1))[0]
    assert unstable.size, "the default uncertainty should destabilise RFC in some samples"
    checked = {"stable": 0, "unstable": 0}
    for i in [*unstable[:2], *np.nonzero(r.stable[k].all(axis=1))[0][:2]]:
        model = DeflectionModel(perturbed_calibration(cal, r.samples, i))
        for law in ("ppf", "rfc"):
            kk = r.law_index(law)
            for j, deg in enumerate(r.deflections_deg):
                setting = r.settings[kk].at(deg)
                law_ss = continuous_ss(law, setting.gain, setting.zeta_c, setting.omega_c_hz)
                poles = _control_closed_loop_poles(model, law_ss, deg)
                stable = bool(poles.real.max() < 0)
                assert stable == r.stable[kk, i, j], (law, i, deg)
                checked["stable" if stable else "unstable"] += 1
                if not stable:
                    assert poles.real.max() == pytest.approx(r.max_pole_real[kk, i, j], rel=1e-6)
    print(checked)
    assert checked["stable"] and checked["unstable"]


def _rolled_off_rfc_ss(setting) -> control.StateSpace:
    """rfc_lp written out here: RFC times a second-order low-pass of damping 0.3 at the
    setting's absolute corner."""
    wc, wl = 2 * np.pi * setting.omega_c_hz, 2 * np.pi * setting.omega_lp_hz
    rfc = control.tf([-setting.gain, 0.0, 0.0], [1.0, 2 * setting.zeta_c * wc, wc**2])
    return control.ss(rfc * control.tf([wl**2], [1.0, 0.6 * wl, wl**2]))


def test_rolled_off_rfc_is_tuned_per_deflection_and_keeps_its_absolute_corner(client2, tmp_path):
    """rfc_lp enters the study as it is used: tuned at each deflection with its corner searched
    (zero uncertainty reproduces tune_rolloff), and on a perturbed plant the damper keeps its
    nominal corner in Hz, checked against python-control's poles of the closed loop."""
    from flexhinge_tuning.rolloff import tune_rolloff

    zero = load_uncertainty(_write_toml(tmp_path / "zero.toml", _zero_doc()))
    kwargs = dict(deflections=(8.5,), grid=9)
    nominal = robustness_response(client2, "model", ("rfc_lp",), 2, zero, seed=3, **kwargs)
    tuning = tune_rolloff(ModelSource("model"), 8.5, grid=9)
    (setting,) = nominal.settings[0].per_deflection
    e = tuning.result.evaluations[0]
    assert nominal.settings[0].normalised is None and setting.lp_ratio == tuning.lp_ratio
    assert setting.omega_lp_hz == pytest.approx(tuning.lp_ratio * e.omega_par_hz, rel=1e-12)
    assert np.all(nominal.peak_reduction_db[0, :, 0] == e.peak_reduction_db)
    assert "lp_ratio" in robustness_section(nominal)

    doc = _zero_doc()
    doc["parasitic_frequency"]["factor"] = {"distribution": "normal", "mean": 1.0, "std": 0.05}
    # this optimum (corner 6 omega_par) loses stability between 0.1 and 0.14 ms of added delay
    doc["delay"]["added_s"] = {"distribution": "uniform", "low": 0.0, "high": 0.0002}
    moved = load_uncertainty(_write_toml(tmp_path / "moved.toml", doc))
    r = robustness_response(client2, "model", ("rfc_lp",), 8, moved, seed=4, **kwargs)
    cal = load_calibration("model")
    verdicts = []
    for i in range(r.n_samples):
        model = DeflectionModel(perturbed_calibration(cal, r.samples, i))
        assert model.parasitic_frequency_hz(8.5) != pytest.approx(setting.omega_par_hz, rel=1e-3)
        poles = _control_closed_loop_poles(model, _rolled_off_rfc_ss(r.settings[0].at(8.5)), 8.5)
        verdicts.append(bool(poles.real.max() < 0))
        if not verdicts[-1]:
            assert poles.real.max() == pytest.approx(r.max_pole_real[0, i, 0], rel=1e-6)
    assert verdicts == list(r.stable[0, :, 0])
    assert 0 < sum(verdicts) < len(verdicts)  # both verdicts occur


def test_ppf_is_more_robust_than_rfc_under_the_default_uncertainty(default_study):
    r = default_study
    ppf, rfc = r.probability_stable("ppf"), r.probability_stable("rfc")
    print(f"P(stable) PPF {ppf[0]:.3f} [{ppf[1]:.3f}, {ppf[2]:.3f}], "
          f"RFC {rfc[0]:.3f} [{rfc[1]:.3f}, {rfc[2]:.3f}]")  # fmt: skip
    for law in r.laws:
        print(law, "peak dB 5/50/95", r.quantiles(law, "peak_reduction_db"),
              "H2 5/50/95", r.quantiles(law, "h2_reduction"))  # fmt: skip
    n_stable = [int(r.stable_everywhere(law).sum()) for law in ("ppf", "rfc")]
    table = [[n, r.n_samples - n] for n in n_stable]
    p_value = scipy.stats.fisher_exact(table, alternative="greater").pvalue
    print(f"stable PPF {n_stable[0]}, RFC {n_stable[1]} of {r.n_samples}: Fisher p {p_value:.4f}")
    assert ppf[0] > rfc[0]
    assert p_value < 0.05
    # and where both are stable, PPF's worst peak reductions are not below RFC's
    assert r.quantiles("ppf", "peak_reduction_db")[0] > r.quantiles("rfc", "peak_reduction_db")[0]
    md = robustness_section(r)
    assert "| PPF |" in md and "| RFC |" in md and f"{100 * rfc[0]:.1f} %" in md


# -- the command line --------------------------------------------------------------------------


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).parent / "flexhinge-robustness"
    return subprocess.run([str(exe), *args], cwd=cwd, capture_output=True, text=True, timeout=280)


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture
def running_scheduler(tmp_path):
    """A dask scheduler and one worker started with dask's own command line, on 127.0.0.1."""
    dask_cli = str(Path(sys.executable).parent / "dask")
    address = f"tcp://127.0.0.1:{_free_port()}"
    scheduler = subprocess.Popen(
        [dask_cli, "scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1],
         "--no-dashboard", "--dashboard-address", "127.0.0.1:0"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    worker = subprocess.Popen(
        [dask_cli, "worker", address, "--nworkers", "1", "--nthreads", "1", "--host",
         "127.0.0.1", "--no-dashboard", "--local-directory", str(tmp_path / "dask-worker")],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        yield address
    finally:
        for proc in (worker, scheduler):
            proc.terminate()
        for proc in (worker, scheduler):
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_cli_on_a_running_scheduler(tmp_path, running_scheduler):
    out = tmp_path / "study"
    run = _cli("--samples", "2", "--scheduler", running_scheduler, "--grid", "7",
               "--deflections", "5.7", "--laws", "ppf", "--out", str(out),
               cwd=tmp_path)  # fmt: skip
    print(run.stdout, run.stderr)
    assert run.returncode == 0
    doc = json.loads((out / "robustness.json").read_text())
    assert doc["scheduler"] == running_scheduler and doc["n_workers"] == 1
    assert list(doc["laws"]) == ["ppf"]


def test_cli_unreachable_scheduler_is_one_line(tmp_path):
    address = f"tcp://127.0.0.1:{_free_port()}"
    run = _cli("--samples", "2", "--scheduler", address, "--out", str(tmp_path / "o"),
               cwd=tmp_path)  # fmt: skip
    print(run.stderr)
    assert run.returncode == 2
    assert run.stderr.count("\n") == 1 and address in run.stderr
    assert not (tmp_path / "o").exists()


def test_cli_end_to_end(tmp_path):
    out = tmp_path / "study"
    run = _cli("--samples", "4", "--laws", "ppf,rfc", "--calibration", "model",
               "--uncertainty", str(default_uncertainty_path()), "--out", str(out),
               "--workers", "1", "--seed", "3", "--grid", "7", "--deflections", "5.7",
               cwd=tmp_path)  # fmt: skip
    print(run.stdout, run.stderr)
    assert run.returncode == 0
    assert not any(word in run.stderr + run.stdout for word in BAD_WORDS)
    assert sorted(p.name for p in out.iterdir()) == [
        "robustness.json", "robustness.md", "robustness.png",
    ]  # fmt: skip
    doc = json.loads((out / "robustness.json").read_text())
    assert doc["n_samples"] == 4 and doc["seed"] == 3 and doc["deflections_deg"] == [5.7]
    assert set(doc["laws"]) == {"ppf", "rfc"}
    for law, entry in doc["laws"].items():
        stable = np.array(entry["stable"])
        assert stable.shape == (4, 1)
        assert entry["probability_stable"] == stable.all(axis=1).mean()
        assert f"{law.upper()}: P(stable) {100 * entry['probability_stable']:.1f} %" in run.stdout
    import matplotlib.image

    png = matplotlib.image.imread(out / "robustness.png")
    assert png.shape[0] > 300 and png.shape[1] > 900
    assert "| PPF |" in (out / "robustness.md").read_text()


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (("--samples", "0"), "--samples must be an integer >= 1, got 0"),
        (("--laws", "ppf,pid"), "--laws must be some of"),
        (("--workers", "two"), "--workers must be an integer >= 1, got 'two'"),
        (("--deflections", "40"), "--deflections must be in [-"),
        (("--calibration", "nope.toml"), "nope.toml: file: cannot be read"),
    ],
)
def test_cli_bad_arguments_are_one_line(tmp_path, args, expected):
    run = _cli(*args, "--out", str(tmp_path / "o"), cwd=tmp_path)
    print(run.stderr)
    assert run.returncode == 2
    assert run.stderr.count("\n") == 1 and expected in run.stderr
    assert "Traceback" not in run.stderr
    assert not (tmp_path / "o").exists()


def test_cli_bad_uncertainty_file_is_one_line(tmp_path):
    doc = _default_doc()
    doc["delay"]["added_s"] = {"distribution": "uniform", "low": 0.0, "high": 0.02}
    bad = _write_toml(tmp_path / "my.toml", doc)
    run = _cli("--uncertainty", str(bad), "--out", str(tmp_path / "o"), cwd=tmp_path)
    print(run.stderr)
    assert run.returncode == 2
    assert run.stderr == (
        f"flexhinge-robustness: {bad}: delay.added_s: support [0, 0.02] is outside the allowed "
        "range [0, 0.005] s\n"
    )
    assert not (tmp_path / "o").exists()
    broken = tmp_path / "broken.toml"
    broken.write_text("[delay\nadded_s = 1\n")
    run = _cli("--uncertainty", str(broken), cwd=tmp_path)
    assert run.returncode == 2 and run.stderr.count("\n") == 1
    assert f"{broken}: line 1: invalid TOML" in run.stderr
