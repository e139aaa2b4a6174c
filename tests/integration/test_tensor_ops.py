"""``benchmarks/tensor_ops.py``'s counter on the tests' CSAIL slice: the graph program counts one
replay per matched scan, per reading's motion step and per captured map-update part, the two
programs run the same filter, and ``--set`` reaches the filter's config (a count that ignored it
would quote the default's figures)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SLICE = REPO / "tests" / "data" / "mit-csail-300.clf.gz"
READINGS = 300  # the whole slice: the robot stands still for its first ~100 readings
PARTICLES = 4


@pytest.fixture(scope="module")
def tensor_ops():
    spec = importlib.util.spec_from_file_location(
        "tensor_ops", REPO / "benchmarks" / "tensor_ops.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def log():
    from slam_ann.io.carmen import read_carmen

    return read_carmen(SLICE, max_range=80.0, time_offset=0.0).select(slice(0, READINGS))


@pytest.fixture(scope="module")
def counts(tensor_ops, log):
    return {
        program: tensor_ops.count(log, "gmapping_carmen", 1, PARTICLES, program)
        for program in ("eager", "graphs")
    }


def test_graph_program_counts_one_replay_per_matched_scan(counts):
    eager, graphs = counts["eager"], counts["graphs"]
    assert eager["processed"] == graphs["processed"] > 3
    matched = graphs["processed"] - 1  # the first processed scan is only integrated
    replays = graphs["graph_replays_by_stage"]
    assert replays["scan_match"] == matched and eager["graph_replays"] == 0
    # One motion replay per reading once the filter has a state (from its first processed scan).
    assert graphs["processed"] < replays["motion"] < graphs["readings"]
    # Two map-update parts per scan, less the first meeting of each shape set (uncaptured).
    assert graphs["processed"] <= replays["map_update"] < 2 * graphs["processed"]
    assert graphs["graph_replays"] == sum(replays.values())
    # The same climb (masked there, compacting here) takes the same rounds.
    assert graphs["climb_rounds_per_matched_scan"] == eager["climb_rounds_per_matched_scan"]
    # The likelihood is eager in both programs: the same operations.
    assert graphs["per_scan_by_stage"]["likelihood"] == eager["per_scan_by_stage"]["likelihood"]
    # A replay stands for every round: what is left of the match is its copies in and out.
    rounds = eager["climb_rounds_per_matched_scan"]
    assert (
        eager["scan_match_ops_per_round"] * rounds > 10 * graphs["per_scan_by_stage"]["scan_match"]
    )
    for stage in ("motion", "map_update"):  # captured regions: fewer operations than eager
        assert 2 * graphs["per_scan_by_stage"][stage] < eager["per_scan_by_stage"][stage], stage
    assert graphs["ops_per_processed_scan"] <= 500


def test_set_reaches_the_filter(tensor_ops, log, counts):
    # One particle per chunk: the map update runs once per particle instead of once per scan.
    sets = tensor_ops.parse_sets(["chunk_samples=1"])
    assert sets == {"chunk_samples": 1}
    one = tensor_ops.count(log, "gmapping_carmen", 1, PARTICLES, "eager", sets)
    base = counts["eager"]["per_scan_by_stage"]["map_update"]
    assert one["per_scan_by_stage"]["map_update"] > 0.75 * PARTICLES * base


@pytest.mark.parametrize(
    "item, says", [("chunk_samples", "FIELD=VALUE"), ("nosuch=1", "nosuch"), ("particles=0", "0")]
)
def test_set_refuses_a_bad_field_in_one_line(tensor_ops, item, says):
    with pytest.raises(SystemExit) as err:
        tensor_ops.parse_sets([item])
    message = str(err.value)
    assert message.startswith("error: --set:") and says in message and "\n" not in message
