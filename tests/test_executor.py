"""The executor switch: the same seeded tasks give the same results, in task order, on one process, a local
pool and a local Ray cluster; a failed task is retried once and then reported with its seed; streams run
a bounded number of tasks ahead of their consumer."""
import os
from pathlib import Path

import numpy as np
import pytest

from painter.errors import InputError
from painter.executor import Executor, TaskFailed, TaskFailure, chunks, parse_spec, stream

TINY = {"width": 320, "height": 180}


def draw(spec):
    """A seeded task: all randomness from (seed, index); optionally fails or crashes its worker once."""
    marker = spec.get("marker")
    if marker:
        Path(marker, f"started-{spec['index']}").touch()
    once = spec.get("once")
    if once and not Path(once).exists():
        Path(once).touch()
        if spec.get("crash"):
            os._exit(3)
        raise RuntimeError("flaky sensor")
    if spec.get("fail"):
        raise ValueError(f"bad task {spec['index']}")
    rng = np.random.default_rng([spec["seed"], spec["index"]])
    return {"index": spec["index"], "x": rng.standard_normal(3).tolist(), "pid": os.getpid()}


def _tasks(n, seed=5, **extra):
    return [{"seed": seed, "index": i, **extra} for i in range(n)]


def _values(results):
    return [(r["index"], r["x"]) for r in results]


@pytest.fixture(scope="module")
def local2():
    """One local pool of 2 worker processes for all local tests (spawning them is the slow part)."""
    with Executor("local", workers=2, progress=False) as ex:
        yield ex


@pytest.fixture(scope="module")
def ray_executor():
    """One local Ray cluster (2 CPUs, 127.0.0.1) started on the fly by the executor, for all Ray tests."""
    pytest.importorskip("ray")
    ex = Executor("ray", workers=2, progress=False)
    saved = os.environ.get("RAY_ADDRESS")
    os.environ["RAY_ADDRESS"] = "127.0.0.1:1"  # another cluster named: `ray` must still start its own
    try:
        assert ex.workers == 2
    finally:
        os.environ.pop("RAY_ADDRESS") if saved is None else os.environ.__setitem__("RAY_ADDRESS", saved)
    yield ex
    ex.close()
    import ray

    assert not ray.is_initialized()


@pytest.mark.parametrize("spec, want", [("local", ("local", None)), ("ray", ("ray", None)),
                                        ("ray://127.0.0.1:10001", ("ray", "ray://127.0.0.1:10001"))])
def test_executor_specs_parse(spec, want):
    assert parse_spec(spec) == want


@pytest.mark.parametrize("spec", ["dask", "ray://", "ray://127.0.0.1", "ray://127.0.0.1:99999", "local2"])
def test_bad_executor_specs_are_refused(spec):
    with pytest.raises(InputError, match="--executor"):
        Executor(spec)


def test_chunks_cover_every_item_once():
    for total, size in [(10, 4), (12, 4), (3, 8), (0, 2), (1, 1)]:
        specs = chunks(total, size, seed=3, cond="train")
        items = [i for c in specs for i in range(c["start"], c["start"] + c["n"])]
        assert items == list(range(total)) and all(0 < c["n"] <= size for c in specs)
        assert [c["index"] for c in specs] == list(range(len(specs)))
        assert all(c["seed"] == 3 and c["cond"] == "train" for c in specs)
    with pytest.raises(InputError):
        chunks(5, 0, 1)


def test_local_pool_keeps_task_order_and_matches_one_process(local2):
    tasks = _tasks(12)
    with Executor("local", workers=1, progress=False) as one:
        serial = one.map(draw, tasks)
    run = local2.tasks_run
    pooled = local2.map(draw, tasks)
    assert _values(pooled) == _values(serial) == [(t["index"], draw(t)["x"]) for t in tasks]
    assert {r["pid"] for r in serial} == {os.getpid()}
    assert os.getpid() not in {r["pid"] for r in pooled}
    assert local2.tasks_run - run == 12 and local2.workers == 2


def test_a_failing_task_is_retried_once_then_reported_with_its_seed(local2, tmp_path):
    tasks = _tasks(4, seed=11)
    tasks[1]["once"] = str(tmp_path / "flaky")  # fails on the first attempt only
    tasks[2]["fail"] = True  # fails on every attempt
    before = (local2.tasks_run, local2.tasks_failed, local2.tasks_retried)
    out = local2.map(draw, tasks)
    assert isinstance(out[2], TaskFailure) and out[2].seed == 11 and out[2].index == 2
    assert out[2].attempts == 2 and "bad task 2" in out[2].error
    assert [r["index"] for i, r in enumerate(out) if i != 2] == [0, 1, 3]
    after = (local2.tasks_run, local2.tasks_failed, local2.tasks_retried)
    assert tuple(a - b for a, b in zip(after, before)) == (4, 1, 2)
    with pytest.raises(TaskFailed, match=r"task 2 \(seed 11\)") as err:
        local2.map(draw, tasks, failures="raise")
    assert len(err.value.results) == 4 and err.value.results[0]["index"] == 0


def test_a_crashed_local_worker_is_replaced_and_its_task_retried(local2, tmp_path):
    tasks = _tasks(6, seed=2)
    tasks[3].update(once=str(tmp_path / "crash"), crash=True)
    out = local2.map(draw, tasks)
    assert _values(out) == _values([draw(t) for t in _tasks(6, seed=2)])


def test_ray_matches_the_local_pool_and_retries(ray_executor, local2, tmp_path):
    tasks = _tasks(10, seed=7)
    local = local2.map(draw, tasks)
    import ray

    assert ray_executor.workers == 2
    assert {n["NodeManagerAddress"] for n in ray.nodes()} == {"127.0.0.1"}  # a private cluster
    assert _values(ray_executor.map(draw, tasks)) == _values(local)
    tasks[4]["once"] = str(tmp_path / "flaky")
    tasks[6].update(once=str(tmp_path / "crash"), crash=True)  # the Ray worker process dies
    tasks[8]["fail"] = True
    out = ray_executor.map(draw, tasks)
    assert isinstance(out[8], TaskFailure) and out[8].seed == 7
    assert _values([r for i, r in enumerate(out) if i != 8]) == _values([r for i, r in enumerate(local) if i != 8])


def test_stream_yields_in_task_order_and_runs_a_bounded_number_ahead(ray_executor, tmp_path):
    tasks = _tasks(16, seed=9, marker=str(tmp_path))
    it = stream(draw, tasks, ray_executor, ahead=3)
    first = next(it)
    assert first["index"] == 0
    assert len(list(tmp_path.glob("started-*"))) <= 3  # the rest waits for the consumer
    rest = list(it)
    assert _values([first] + rest) == _values([draw(t) for t in _tasks(16, seed=9)])
    with pytest.raises(TaskFailed, match="seed 9"):
        list(stream(draw, _tasks(3, seed=9, fail=True), "local"))


def test_evaluate_is_identical_on_one_process_two_workers_and_ray(local2, ray_executor):
    from reader.roundtrip import evaluate

    kw = dict(trials=2, letters="SV", conditions=TINY, negatives=1, seed=4, progress=False)
    one = evaluate(workers=1, **kw)
    two = evaluate(executor=local2, **kw)
    on_ray = evaluate(executor=ray_executor, **kw)
    assert one["results"] == two["results"] == on_ray["results"]
    drop = ("seconds", "workers", "executor")
    assert {k: v for k, v in one["summary"].items() if k not in drop} == \
        {k: v for k, v in on_ray["summary"].items() if k not in drop}
    s = on_ray["summary"]
    assert (s["tasks_run"], s["tasks_failed"], s["failures"]) == (3, 0, [])
    assert s["executor"] == "ray" and s["workers"] == 2 and two["summary"]["workers"] == 2


def test_evaluate_counts_a_trial_that_failed(tmp_path):
    from reader.roundtrip import evaluate

    (tmp_path / "s_1.csv").write_text("not,an\nimu,recording\n")  # named for its letter, garbled inside
    res = evaluate(trials=1, gestures=str(tmp_path), conditions=TINY, seed=6, progress=False)
    s = res["summary"]
    assert (s["tasks_run"], s["tasks_failed"], s["trials"]) == (1, 1, 0)
    assert s["failures"][0]["index"] == 0 and s["failures"][0]["seed"] == 6 and s["failures"][0]["task"] == "trial"


def test_evaluate_refuses_a_bad_executor_in_one_line(capsys):
    from reader.cli import main

    assert main(["evaluate", "--trials", "1", "--executor", "spark://x"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--executor" in err[0]
