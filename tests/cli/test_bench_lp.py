import json

from typer.testing import CliRunner

from showctl.cli import app

runner = CliRunner()


def test_help_lists_commands():
    r = runner.invoke(app, ["--help"])
    assert r.exit_code == 0
    assert "bench" in r.output


def test_bench_lp_json():
    r = runner.invoke(app, ["bench", "lp", "--n", "3", "--sizes", "5,50", "--json", "-b", "highs", "-b", "scipy"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.output)
    rows = data["rows"]
    assert {(x["backend"], x["n_constraints"]) for x in rows} == {("highs", 5), ("scipy", 5), ("highs", 50), ("scipy", 50)}
    assert all(x["failures"] == 0 and x["rows_after_pruning"] == x["n_constraints"] for x in rows)


def test_bench_lp_table():
    r = runner.invoke(app, ["bench", "lp", "--n", "2", "--sizes", "5", "-b", "highs"])
    assert r.exit_code == 0
    assert "highs" in r.output


def test_unknown_backend_exit_2_no_traceback():
    r = runner.invoke(app, ["bench", "lp", "--n", "2", "-b", "nope"])
    assert r.exit_code == 2
    assert "Traceback" not in r.output


def test_bench_lp_batched_vertex_json():
    r = runner.invoke(app, ["bench", "lp", "--n", "12", "--sizes", "5,200", "--json", "-b", "vertex", "-b", "highs", "--prune"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.output)
    assert data["batch"] is True
    rows = {(x["backend"], x["n_constraints"]): x for x in data["rows"]}
    for size in (5, 200):
        v, h = rows[("vertex", size)], rows[("highs", size)]
        assert v["batched"] and v["batch_size"] == 12 and not h["batched"] and h["batch_size"] == 1
        assert v["failures"] == 0 and h["failures"] == 0
        assert v["rows_after_pruning"] == h["rows_after_pruning"]  # the same LPs


def test_bench_lp_no_batch_times_vertex_one_at_a_time():
    r = runner.invoke(app, ["bench", "lp", "--n", "3", "--sizes", "5,50", "--json", "-b", "vertex", "--no-batch"])
    assert r.exit_code == 0, r.output
    rows = json.loads(r.output)["rows"]
    assert len(rows) == 2
    for row in rows:
        assert not row["batched"] and row["batch_size"] == 1 and row["failures"] == 0
