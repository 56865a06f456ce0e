"""The bench runner: plan order, the side-by-side schedule, and a run of stand-in benches
in worker processes (real benches are tested in their own files)."""

import json
import textwrap

import pytest

import benches._runner as runner

FAKES = {
    "fake_a": "NEEDS = ()\n",
    "fake_b": 'NEEDS = ("fake_a",)\n',
    "fake_t": "TIMED = True\n",
}
BODY = """
from dataclasses import dataclass
from benches._report import BenchOutput, Table

@dataclass(frozen=True)
class Config:
    size: int = 2

    @classmethod
    def quick(cls):
        return cls(1)

    @classmethod
    def full(cls):
        return cls()

def run(config, inputs=None):
    got = sorted(inputs) if inputs else []
    upstream = [inputs[n]["data"]["value"] for n in got] if inputs else []
    data = {"value": config.size * 10, "inputs": got, "upstream": upstream}
    return BenchOutput(data=data, tables=[Table("t", ["k"], [[config.size]])])
"""


@pytest.fixture
def fakes(tmp_path, monkeypatch):
    for name, head in FAKES.items():
        (tmp_path / f"{name}.py").write_text(head + textwrap.dedent(BODY))
    monkeypatch.syspath_prepend(str(tmp_path))  # spawned workers inherit sys.path
    monkeypatch.setattr(runner, "BENCHES", {n: n for n in FAKES})
    return tmp_path


def test_a_summary_bench_runs_after_what_it_needs():
    assert runner.plan(["energy_snr"]) == ["throughput", "odometry", "ekf", "energy_snr"]
    assert runner.plan(list(runner.BENCHES))[-1] == "energy_snr"
    assert runner.plan(["ekf", "energy_snr"]) == ["ekf", "throughput", "odometry", "energy_snr"]


def test_schedule_honours_needs_jobs_and_a_timed_bench_alone(fakes):
    order = runner.plan(["fake_a", "fake_b", "fake_t"])
    # Idle: the timed bench first, alone; nothing starts beside it.
    assert runner.next_to_start(order, {}, [], 2) == ["fake_t"]
    assert runner.next_to_start(["fake_a", "fake_b"], {}, ["fake_t"], 2) == []
    # fake_b waits for fake_a; the job limit counts what runs.
    assert runner.next_to_start(["fake_a", "fake_b"], {"fake_t": {}}, [], 2) == ["fake_a"]
    assert runner.next_to_start(["fake_b"], {}, ["fake_a"], 2) == []
    assert runner.next_to_start(["fake_b"], {"fake_a": {}}, [], 1) == ["fake_b"]
    # The timed bench waits for the machine to be idle.
    assert runner.next_to_start(["fake_t"], {}, ["fake_a"], 4) == []


@pytest.mark.parametrize("jobs", [1, 2])
def test_main_runs_every_bench_and_passes_results_on(fakes, jobs):
    out = fakes / f"out{jobs}"
    assert runner.main(["--quick", "--jobs", str(jobs), "--out", str(out)]) == 0
    data = {n: json.loads((out / f"{n}.json").read_text()) for n in FAKES}
    assert data["fake_b"]["inputs"] == ["fake_a"] and data["fake_b"]["upstream"] == [10]
    assert all(d["meta"]["quick"] and d["value"] == 10 for d in data.values())
    assert (out / "fake_t.md").read_text().startswith("# fake_t")


def test_bad_jobs_is_refused():
    with pytest.raises(SystemExit):
        runner.main(["--jobs", "0"])
