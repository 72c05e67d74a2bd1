"""Every command in the README's ``bash`` code blocks is run, so the README cannot drift.

Each command has a plan here, chosen explicitly: run as written; run while the graph runs (the
README runs them next to ``flexhinge-bringup``); run with no graph running ("alone": a replay
refuses to mix with a live rig); run for a few seconds and stop with Ctrl-C
(SIGINT) as a user would; or, where a command runs for minutes, a shorter form of the same
command named next to it.  A README command without a plan, or a plan whose command left the
README, fails the first test.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
QUICK_IDENT = " --deflections 0 --period 0.2 --periods 2 --drop 1 --settle 0.2 --tolerance 0"
#: the shortest identification an FRF (two averaged periods) can be estimated from
FRF_IDENT = " --deflections 0 --period 0.5 --periods 3 --drop 1 --settle 0.2 --tolerance 0"
LOOP_IDENT = " --deflections 2.8 --period 0.5 --periods 3 --drop 1 --settle 0.2 --tolerance 0"

# command as written in the README -> (plan, command actually run, or None for as written)
PLANS: dict[str, tuple[str, str | None]] = {
    # the main job runs for minutes: its script is checked, its steps are run short
    "bash tools/main.sh": (
        "run",
        "bash -n tools/main.sh && flexhinge-model-summary --out out && flexhinge-experiment --help",
    ),
    "bash tools/test.sh": ("run", "bash tools/test.sh --collect-only -q tests/test_env_sh.py"),
    "source tools/env.sh": ("run", None),
    "flexhinge-model-summary --calibration rig": ("run", None),
    "flexhinge-bringup": ("interrupt", None),
    "flexhinge-bringup --mode multiprocess": ("interrupt", None),
    "flexhinge-bringup --mode multiprocess --respawn": ("interrupt", None),
    "flexhinge-bringup --params-file my_rig.yaml "
    "--ros-args -p nominal_holder:deflection_deg:=8.5": ("interrupt", None),
    "flexhinge-bringup --foxglove": ("interrupt", None),
    "flexhinge-foxglove": ("graph-interrupt", None),
    "flexhinge-param set /nominal_holder deflection_deg:=8.5": ("graph", None),
    "flexhinge-param set /damper_a law:=ppf gm:=48.4 omega_par_hz:=41 gain_ratio:=0.51 "
    "zeta_c:=0.12 freq_ratio:=1.3": ("graph", None),
    "flexhinge-param get /damper_a law gain_ratio": ("graph", None),
    "flexhinge-param list /plant": ("graph", None),
    "flexhinge-param dump /damper_a -o damper_a.yaml": (
        "graph",
        "flexhinge-param dump /damper_a -o damper_a.yaml && "
        "flexhinge-param load /damper_a damper_a.yaml",
    ),
    # four deflections of 4 s chirps take minutes: one deflection of short chirps
    "flexhinge-ident -o ident_F": ("graph", "flexhinge-ident -o ident_F" + QUICK_IDENT),
    "flexhinge-ident --input V1a --voltage 20 --loop closed --deflections 8.5 -o ident_V1a": (
        "graph",
        "flexhinge-ident --input V1a --voltage 20 --loop closed -o ident_V1a" + QUICK_IDENT,
    ),
    "flexhinge-bag info bags/example_ident": ("run", None),
    "flexhinge-bag record -o run1": ("graph-interrupt", None),
    "flexhinge-bag record -o run2 /rig/sensors /clock": ("graph-interrupt", None),
    # replay in the original timing lasts as long as the recording's rig time: as fast as it can
    "flexhinge-bag replay run1": ("alone", "flexhinge-bag replay run1 --fast"),
    "flexhinge-bag replay run1 --topics /rig/sensors --remap /rig/sensors:=/old/sensors": (
        "alone",
        "flexhinge-bag replay run1 --topics /rig/sensors --remap /rig/sensors:=/old/sensors --fast",
    ),
    # deflection schedules: a short table from the model, short identification bags for the
    # table from bags, and the live switch to a scheduled damper
    "flexhinge-schedule --model rig --leafspring a -o sched_a.json": (
        "run",
        "flexhinge-schedule --model rig --leafspring a --deflections 0,8.5 -o sched_a.json",
    ),
    "flexhinge-schedule --bags out/bags/open_loop_F out/bags/open_loop_V1a -o sched_a.json": (
        "graph",
        "mkdir -p out/bags && flexhinge-ident -o out/bags/open_loop_F"
        + FRF_IDENT
        + " && flexhinge-ident --input "
        "V1a -o out/bags/open_loop_V1a" + FRF_IDENT + " && flexhinge-schedule --bags "
        "out/bags/open_loop_F out/bags/open_loop_V1a -o sched_a.json",
    ),
    "flexhinge-param set /damper_a law:=ppf gain_ratio:=0.51 zeta_c:=0.12 freq_ratio:=1.3 "
    "schedule:=$PWD/sched_a.json": (
        "graph",
        "flexhinge-schedule --model rig --deflections 0,8.5 -o sched_a.json && "
        "flexhinge-param set /damper_a law:=ppf gain_ratio:=0.51 zeta_c:=0.12 freq_ratio:=1.3 "
        "schedule:=$PWD/sched_a.json && flexhinge-param set /damper_a law:=off",
    ),
    # the rolled-off RFC tuned on bags: short bags at the one deflection it names, the damper
    # loops swept to 800 Hz (0.5 s periods: 2 Hz lines, coarser than the 0.25 Hz it advises)
    "flexhinge-tune --bags out/bags/open_loop_F out/bags/open_loop_V1a out/bags/open_loop_V2a "
    "--loop-bags out/bags/open_loop_V1a_wide out/bags/open_loop_V2a_wide --law rfc_lp "
    "--lp-ratio 1.5 2 2.5 3 4 6 --ms-loop mimo --deflections 2.8": (
        "graph",
        "rm -rf out/bags && mkdir -p out/bags && for i in F V1a V2a; do flexhinge-ident --input "
        "$i -o out/bags/open_loop_$i" + LOOP_IDENT + " || exit 1; done && for i in V1a V2a; do "
        "flexhinge-ident --input $i --f1 800 -o out/bags/open_loop_${i}_wide"
        + LOOP_IDENT
        + " || exit 1; done && flexhinge-tune --bags out/bags/open_loop_F out/bags/open_loop_V1a "
        "out/bags/open_loop_V2a --loop-bags out/bags/open_loop_V1a_wide "
        "out/bags/open_loop_V2a_wide --law rfc_lp --lp-ratio 1.5 2 2.5 3 4 6 --ms-loop mimo "
        "--deflections 2.8",
    ),
    # run3 is a recording killed with SIGKILL, made first
    "flexhinge-bag recover run3": (
        "graph",
        "(flexhinge-bag record -o run3 & pid=$!; for i in $(seq 600); do "
        "ls run3/*.mcap >/dev/null 2>&1 && break; sleep 0.1; done; sleep 3; "
        "kill -9 $pid; wait $pid; true) && "
        "flexhinge-bag recover run3 && flexhinge-bag info run3_recovered",
    ),
}


def readme_commands() -> list[str]:
    """Commands of the README's bash blocks, comments stripped, in order."""
    commands = []
    for block in re.findall(r"```bash\n(.*?)```", README.read_text(), flags=re.S):
        for line in re.sub(r"\\\n\s*", "", block).splitlines():  # continued lines joined
            command = line.split("  #")[0].split(" # ")[0].strip()
            if command:
                commands.append(command)
    return commands


def test_every_readme_command_has_a_plan() -> None:
    commands = readme_commands()
    assert set(commands) == set(PLANS), (
        f"without a plan: {sorted(set(commands) - set(PLANS))}; "
        f"no longer in the README: {sorted(set(PLANS) - set(commands))}"
    )


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    """A folder as a user's: the repository's tools and bags, a copy of the params file."""
    folder = tmp_path_factory.mktemp("readme")
    for name in ("tools", "bags", "tests"):
        (folder / name).symlink_to(ROOT / name)
    shutil.copy(ROOT / "flexhinge_bringup" / "config" / "rig.yaml", folder / "my_rig.yaml")
    return folder


def _shell(command: str) -> list[str]:
    return ["bash", "-c", f"source tools/env.sh >/dev/null && {command}"]


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONWARNINGS="ignore")


def _clean(output: str) -> None:
    for word in ("Traceback", "FATAL", "[ERROR]", "Exception"):
        assert word not in output, output


def _interrupt(command: str, cwd: Path, seconds: float = 6.0) -> str:
    """Run ``command``, let it work ``seconds`` (a recorder: once its bag is open), then Ctrl-C."""
    proc = subprocess.Popen(
        _shell(f"exec {command}"),
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=_env(),
        start_new_session=True,
    )
    output = re.search(r"-o (\S+)", command)
    deadline = time.monotonic() + 120.0
    while output and not list((cwd / output.group(1)).glob("*.mcap")):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()[0]
        time.sleep(0.1)
    time.sleep(seconds)
    assert proc.poll() is None, proc.communicate()[0]
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out
    return out


class Graph:
    """``flexhinge-bringup`` in the background: started for the commands that need it, stopped
    for those that must not meet it (a replay refuses to mix with a live rig)."""

    def __init__(self, workdir: Path) -> None:
        self.workdir = workdir
        self.proc: subprocess.Popen | None = None
        self.log = workdir / "bringup.log"  # a file: a pipe nobody reads fills and stalls it

    def start(self) -> None:
        if self.proc is not None:
            return
        with self.log.open("w") as log:
            self.proc = subprocess.Popen(
                _shell("exec flexhinge-bringup"),
                cwd=self.workdir,
                stdout=log,
                stderr=subprocess.STDOUT,
                text=True,
                env=_env(),
                start_new_session=True,
            )
        deadline = time.monotonic() + 180.0
        while True:  # up once every node answers (the holders are designed at start-up first)
            answered = subprocess.run(
                _shell("flexhinge-param --timeout 5 get /nominal_holder deflection_deg"),
                cwd=self.workdir,
                capture_output=True,
                env=_env(),
            )
            assert self.proc.poll() is None
            if answered.returncode == 0:
                break
            assert time.monotonic() < deadline, answered.stderr

    def stop(self) -> None:
        if self.proc is None:
            return
        self.proc.send_signal(signal.SIGINT)
        self.proc.wait(timeout=60)
        self.proc = None
        out = self.log.read_text()
        assert "Traceback" not in out, out


@pytest.fixture(scope="module")
def graph(workdir: Path):
    runner = Graph(workdir)
    yield runner
    runner.stop()


@pytest.mark.parametrize("command", list(PLANS))
def test_readme_command(command: str, workdir: Path, graph: Graph) -> None:
    plan, replacement = PLANS[command]
    if plan.startswith("graph"):
        graph.start()
    elif plan in ("alone", "interrupt"):  # a second graph must not meet the running one
        graph.stop()
    run = replacement or command
    if plan.endswith("interrupt"):
        _clean(_interrupt(run, workdir))
        return
    done = subprocess.run(
        _shell(run), cwd=workdir, capture_output=True, text=True, timeout=900, env=_env()
    )
    assert done.returncode == 0, done.stdout + done.stderr
    _clean(done.stdout + done.stderr)
