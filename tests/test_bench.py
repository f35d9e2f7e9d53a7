"""Tests of ``cpgjax bench``: the JSON document has its fields and sensible values.

Measurements, not timed tests: nothing asserts a speed target. Tiny batches and short
episodes keep them quick; the MJX and per-process memory cases compile or spawn processes
and are marked slow.
"""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from cpgjax.bench import ROW_FIELDS
from cpgjax.cli import app
from cpgjax.cli.bench import expand_multi

runner = CliRunner()


def bench_json(*args: str) -> dict:
    result = runner.invoke(app, ["bench", *args, "--json"])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def check_rows(doc: dict, n_rows: int) -> None:
    machine = doc["machine"]
    for key in ("cpu", "cores", "jax", "mujoco", "mujoco_mjx", "devices"):
        assert key in machine
    assert machine["cores"] >= 1 and machine["devices"]
    assert len(doc["rows"]) == n_rows
    for row in doc["rows"]:
        for key in ROW_FIELDS:
            assert key in row, key
        assert row["engine_steps_per_s"] > 0 and row["raw_steps_per_s"] > 0
        assert 0 < row["ratio"] < 2, row
        assert row["compile_s"] >= 0
        assert row["peak_host_mb"] > 0
        assert row["peak_device_mb"] is None or row["peak_device_mb"] >= 0


def test_expand_multi_values_after_one_flag():
    args = ["--robot", "a", "b", "--batch", "10", "100", "--seconds", "2", "--json"]
    assert expand_multi(args) == [
        "--robot",
        "a",
        "--robot",
        "b",
        "--batch",
        "10",
        "--batch",
        "100",
        "--seconds",
        "2",
        "--json",
    ]
    assert expand_multi(["--batch", "4", "--batch", "8"]) == ["--batch", "4", "--batch", "8"]


def test_bench_native_json_fields():
    doc = bench_json(
        "--robot", "ghostdog", "nao", "--backend", "native", "--batch", "2", "3",
        "--seconds", "0.2", "--repeats", "1",
    )  # fmt: skip
    check_rows(doc, 4)
    rows = doc["rows"]
    assert [(r["robot"], r["batch"]) for r in rows] == [
        ("ghostdog", 2),
        ("ghostdog", 3),
        ("nao", 2),
        ("nao", 3),
    ]
    for row in rows:
        assert row["backend"] == "native" and row["seconds"] == 0.2
        assert row["nthread"] >= 1
        assert row["physics_steps"] > 0


def test_bench_engine_only_has_null_raw_fields():
    doc = bench_json(
        "--robot", "ghostdog", "--backend", "native", "--batch", "2", "--seconds", "0.2",
        "--repeats", "1", "--no-raw",
    )  # fmt: skip
    (row,) = doc["rows"]
    assert row["engine_steps_per_s"] > 0
    assert row["raw_steps_per_s"] is None and row["ratio"] is None


def test_bench_rejects_bad_input():
    result = runner.invoke(app, ["bench", "--backend", "gpu", "--json"])
    assert result.exit_code == 2
    assert "unknown backend" in result.output
    result = runner.invoke(app, ["bench", "--robot", "ghostdog", "--batch", "0", "--json"])
    assert result.exit_code == 2


@pytest.mark.slow
def test_bench_mjx_json_fields():
    """MJX at batch 2 for 0.05 s: compiles the engine and the bare scan (~30 s on 2 cores)."""
    doc = bench_json(
        "--robot", "ghostdog", "--backend", "mjx", "--batch", "2", "--seconds", "0.05",
        "--repeats", "1",
    )  # fmt: skip
    check_rows(doc, 1)
    assert doc["rows"][0]["backend"] == "mjx"
    assert doc["rows"][0]["compile_s"] > 0


@pytest.mark.slow
def test_bench_memory_mode_runs_one_process_per_case():
    doc = bench_json(
        "--memory", "--robot", "ghostdog", "--backend", "native", "--batch", "2",
        "--memory-seconds", "0.2", "0.4",
    )  # fmt: skip
    rows = doc["rows"]
    assert [r["seconds"] for r in rows] == [0.2, 0.4]
    for row in rows:
        assert row["peak_host_mb"] >= row["peak_host_mb_before_rollout"] > 0
        assert row["control_steps"] > 0 and row["wall_s"] > 0
