"""A small campaign on Dask: a two-worker LocalCluster, a kill and --resume, and a
separately started `dask scheduler` with `dask worker` processes on 127.0.0.1.

Each case must equal the same case flown alone by `quadpilot simulate`, run from
the command the summary prints for it; metrics are compared exactly.  The draws
cover every factor beyond the airframe and noise: vision latency with and
without compensation, each FC loop, start heading, and a ground start.
"""

import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from quadpilot.campaign.cases import simulate_command
from quadpilot.campaign.designs import resolve_designs
from quadpilot.campaign.spec import (
    FACTORS,
    NO_FC_LOOP,
    PER_INPUT_METRICS,
    SCALAR_METRICS,
    load_spec,
)
from quadpilot.campaign.summary import passes, severity
from quadpilot.cli import main
from quadpilot.model.airframe import load_airframe

ROOT = Path(__file__).resolve().parents[1]
N_CASES = 20  # 2 designs × 2 mass scales × 5 draws
SPEC = """
[campaign]
name = "small"
settle_s = 1.5
draws = 5
seed = 12

[designs.ours]
gains = "{gains}"
[designs.attitude]
interface = "attitude"

[factors]
mass_scale = [0.85, 1.15]
inertia_scale = {{ uniform = [0.8, 1.2] }}
noise = {{ choice = ["none", "paper"] }}
seed = {{ integers = [0, 99] }}
vision_latency_ms = {{ choice = [0.0, 40.0] }}
latency_compensation = {{ choice = [true, false] }}
fc_loop = {{ choice = ["emulated", "ardupilot", "px4"] }}
start_heading_deg = {{ uniform = [-180.0, 180.0] }}
start = {{ choice = ["hover", "ground"] }}
duration_s = {duration}

[thresholds]
steady_rms_error_m = 0.02
"""
DURATION_S = 3.0
KILL_DURATION_S = 20.0  # slower cases, so the kill lands while cases are left
KILL_AFTER_PARTS = 5  # of N_CASES one-case batches
START_TIMEOUT_S = 60.0
CAMPAIGN_TIMEOUT_S = 240.0


def write_spec(directory: Path, duration_s: float) -> Path:
    path = directory / "small.toml"
    gains = ROOT / "gains" / "direct-2int.json"
    path.write_text(SPEC.format(gains=gains, duration=duration_s))
    return path


def table(out: Path) -> list[dict]:
    return pq.read_table(out / "results.parquet").to_pylist()


def metrics_of(row: dict) -> dict:
    return {m: row[m] for m in SCALAR_METRICS} | {
        m: [row[f"{m}_{i}"] for i in range(4)] for m in PER_INPUT_METRICS
    }


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    """The campaign on a two-worker LocalCluster, through the CLI."""
    work = tmp_path_factory.mktemp("campaign")
    spec_path = write_spec(work, DURATION_S)
    out = work / "out"
    assert main(["campaign", str(spec_path), "--workers", "2", "--out", str(out)]) == 0
    return spec_path, out


def test_local_cluster_table_has_every_case_once(local_run):
    spec_path, out = local_run
    spec = load_spec(spec_path)
    rows = table(out)
    assert len(rows) == N_CASES == len({r["key"] for r in rows})
    # 40 ms of uncompensated latency loses the vehicle from a ground start; the rest fly.
    lost = [r for r in rows if r["error"] is not None]
    assert lost and all(r["steady_rms_error_m"] is None for r in lost)
    assert all(r["vision_latency_ms"] > 0 and not r["latency_compensation"] for r in lost)
    assert {(r["design"], r["mass_scale"]) for r in rows} == {
        (d, m) for d in ("ours", "attitude") for m in (0.85, 1.15)
    }
    assert {r["noise"] for r in rows} == {"none", "paper"}
    attitude = [r for r in rows if r["design"] == "attitude"]
    assert {r["fc_loop"] for r in attitude} == {"emulated", "ardupilot", "px4"}
    assert {r["fc_loop"] for r in rows if r["design"] == "ours"} == {NO_FC_LOOP}
    late = {r["latency_compensation"] for r in rows if r["vision_latency_ms"] > 0}
    assert late == {True, False}
    assert {r["start"] for r in rows} == {"hover", "ground"}
    assert len({r["start_heading_deg"] for r in rows}) == 5 and all(
        -180 <= r["start_heading_deg"] <= 180 for r in rows
    )
    workers = json.loads((out / "workers.json").read_text())
    assert len(workers) == 2 and sum(w["cases"] for w in workers.values()) == N_CASES
    for w in workers.values():  # every kernel was ready before the first case
        assert w["kernels_after_warmup"] > 0 and w["kernels_now"] == w["kernels_after_warmup"]
    summary = (out / "summary.md").read_text()
    designs = {d.name: d for d in resolve_designs(spec, load_airframe(), out / "designs")}
    for design in ("ours", "attitude"):
        mine = [r for r in rows if r["design"] == design]
        passed = sum(passes(r, spec.thresholds) for r in mine)
        assert f"| {design} | " in summary
        assert f"| {len(mine)} | {passed} | {passed / len(mine):.1%} |" in summary
        worst = max(mine, key=lambda r: severity(r, spec.thresholds))
        factors = {n: worst[n] for n in FACTORS}
        section = summary.split(f"## Worst cases: {design}")[1]
        first_command = section.split("`quadpilot simulate")[1].split("`")[0]
        assert "quadpilot simulate" + first_command == simulate_command(
            factors, designs[design], spec
        )
    px4 = [r for r in rows if r["fc_loop"] == "px4"]
    px4_passed = sum(passes(r, spec.thresholds) for r in px4)
    px4_lost = sum(r["error"] is not None for r in px4)
    row_px4 = summary.split("| fc_loop | px4 | ")[1].split("\n")[0]
    assert row_px4.startswith(f"— | {px4_passed}/{len(px4)}, {px4_lost} lost")  # not for ours
    assert (out / "error_vs_factors.png").stat().st_size > 0
    assert (out / "passfail_map.png").stat().st_size > 0


def test_each_case_equals_quadpilot_simulate_alone(local_run, capsys):
    spec_path, out = local_run
    spec = load_spec(spec_path)
    designs = {d.name: d for d in resolve_designs(spec, load_airframe(), out / "designs")}
    for row in table(out):
        factors = {n: row[n] for n in FACTORS}
        argv = shlex.split(simulate_command(factors, designs[row["design"]], spec))
        assert argv[:2] == ["quadpilot", "simulate"]
        capsys.readouterr()
        code = main(argv[1:])
        alone = capsys.readouterr()
        if row["error"] is None:
            assert code == 0 and json.loads(alone.out) == metrics_of(row), argv
        else:  # simulate prints the metrics up to the loss, and the campaign's reason
            assert code == 1 and row["error"] in alone.err, argv
    # And one in a process of its own, exactly as the summary prints it: on PX4's loop,
    # from the ground, at a heading.
    row = next(r for r in table(out) if r["error"] is None and r["fc_loop"] == "px4"
               and r["start"] == "ground")  # fmt: skip
    factors = {n: row[n] for n in FACTORS}
    argv = shlex.split(simulate_command(factors, designs[row["design"]], spec))
    assert {"--fc-loop", "--start", "--start-yaw"} <= set(argv)
    done = subprocess.run([sys.executable, "-m", "quadpilot", *argv[1:]],
                          capture_output=True, text=True, timeout=CAMPAIGN_TIMEOUT_S)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout) == metrics_of(row)


def test_existing_results_need_resume(local_run, capsys):
    spec_path, out = local_run
    assert main(["campaign", str(spec_path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "--resume" in err and "\n" not in err


def test_resume_after_a_kill_flies_only_the_missing_cases(tmp_path, local_run):
    spec_path = write_spec(tmp_path, KILL_DURATION_S)
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "quadpilot", "campaign", str(spec_path), "--workers", "2",
            "--out", str(out), "--batch-size", "1", "--no-progress"]  # fmt: skip
    proc = subprocess.Popen(argv, cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # fmt: skip
    parts = out / "parts"
    deadline = time.monotonic() + CAMPAIGN_TIMEOUT_S
    try:
        while len(list(parts.glob("part-*.parquet"))) < KILL_AFTER_PARTS:
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline
            time.sleep(0.005)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the client, its nannies and its workers
        proc.wait()
    survivors = {p.name: p.read_bytes() for p in parts.glob("part-*.parquet")}
    finished = {
        r["key"]: r for p in parts.glob("part-*.parquet") for r in pq.read_table(p).to_pylist()
    }
    assert KILL_AFTER_PARTS <= len(finished) < N_CASES
    assert not (out / "results.parquet").exists()

    assert main(["campaign", str(spec_path), "--workers", "2", "--out", str(out), "--resume",
                 "--no-progress"]) == 0  # fmt: skip
    rows = table(out)
    assert len(rows) == N_CASES == len({r["key"] for r in rows})
    workers = json.loads((out / "workers.json").read_text())
    assert sum(w["cases"] for w in workers.values()) == N_CASES - len(finished)
    for row in rows:
        if row["key"] in finished:
            assert row == finished[row["key"]]
    assert len(survivors) == len(finished)  # one case per part: none was half-written


@pytest.fixture
def dask_cluster(tmp_path):
    """`dask scheduler` and two `dask worker` processes on 127.0.0.1; yields the address."""
    scheduler_file = tmp_path / "scheduler.json"
    dask = [sys.executable, "-m", "dask"]
    common = ["--no-dashboard", "--scheduler-file", str(scheduler_file)]

    def start(*args: str) -> subprocess.Popen:
        return subprocess.Popen(
            [*dask, *args, *common], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )

    procs = [start("scheduler", "--host", "127.0.0.1", "--port", "0")]
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not scheduler_file.exists():
            assert procs[0].poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        procs += [start("worker", "--nthreads", "1", "--host", "127.0.0.1") for _ in range(2)]
        yield json.loads(scheduler_file.read_text())["address"]
    finally:
        for proc in reversed(procs):  # workers first: the dask CLI's orderly stop is SIGINT
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_same_campaign_on_a_separate_scheduler_gives_the_same_table(
    local_run, dask_cluster, tmp_path
):
    spec_path, local_out = local_run
    out = tmp_path / "out"
    assert main(["campaign", str(spec_path), "--scheduler", dask_cluster, "--out", str(out),
                 "--no-progress"]) == 0  # fmt: skip
    remote = {r["key"]: r for r in table(out)}
    local = {r["key"]: r for r in table(local_out)}
    assert remote == local
    workers = json.loads((out / "workers.json").read_text())
    assert sum(w["cases"] for w in workers.values()) == N_CASES
    assert all(w["kernels_now"] == w["kernels_after_warmup"] for w in workers.values())
