"""map_tasks (the generic dask layer) and the done-fingerprint of a recording."""

import os
import sys
import time

import cloudpickle
import numpy as np
import pytest

from rbcvision.batch import SYNC, map_tasks, open_client
from rbcvision.batch import fingerprint as fpr
from rbcvision.errors import RbcVisionError

# Worker processes cannot import this test module: ship its functions by value.
cloudpickle.register_pickle_by_value(sys.modules[__name__])


def square_or_fail(x):
    if x < 0:
        raise ValueError(f"negative {x}")
    return x * x


def flaky(path):
    """Fail on the first call for a given file, succeed on the next."""
    marker = f"{path}.seen"
    if not os.path.exists(marker):
        open(marker, "w").close()
        raise RuntimeError("first attempt fails")
    return "ok"


@pytest.fixture
def client(batch_client):
    return batch_client


@pytest.mark.parametrize("mode", ["sync", "dask"])
def test_map_tasks_keeps_order_and_every_outcome(mode, client):
    items = [3, -1, 0, 5, -2]
    seen = []
    kwargs = {"scheduler": SYNC} if mode == "sync" else {"client": client}
    outcomes = map_tasks(square_or_fail, items, retries=1, on_done=seen.append, **kwargs)
    assert [o.index for o in outcomes] == list(range(len(items)))
    assert [o.value for o in outcomes] == [9, None, 0, 25, None]
    assert [o.ok for o in outcomes] == [True, False, True, True, False]
    assert outcomes[1].error == "ValueError: negative -1"
    assert all(o.seconds >= 0 for o in outcomes if o.ok)
    assert len(seen) == len(items)  # the callback saw every outcome, once
    assert sorted(o.index for o in seen) == list(range(len(items)))


@pytest.mark.parametrize("mode", ["sync", "dask"])
def test_map_tasks_retries_an_exception(mode, client, tmp_path):
    paths = [str(tmp_path / f"f{i}") for i in range(3)]
    kwargs = {"scheduler": SYNC} if mode == "sync" else {"client": client}
    ok = map_tasks(flaky, paths, retries=1, **kwargs)
    assert all(o.value == "ok" for o in ok)
    for p in paths:
        os.unlink(f"{p}.seen")
    failed = map_tasks(flaky, paths, retries=0, **kwargs)
    assert all(o.error == "RuntimeError: first attempt fails" for o in failed)


def test_map_tasks_workers_on_dask_run_in_other_processes(client):
    outcomes = map_tasks(lambda _: os.getpid(), range(4), client=client)
    assert os.getpid() not in {o.value for o in outcomes}
    assert all(o.worker.startswith("tcp://") for o in outcomes)


def test_map_tasks_rejects_negative_retries():
    with pytest.raises(RbcVisionError, match="retries"):
        map_tasks(square_or_fail, [1], scheduler=SYNC, retries=-1)


def test_open_client_unreachable_scheduler_is_a_user_error():
    with pytest.raises(RbcVisionError, match="cannot reach"), \
            open_client("tcp://127.0.0.1:9", timeout=1):
        pass


def _write(path, data: bytes):
    path.write_bytes(data)
    return path


def test_input_checksum_sees_head_tail_size_mtime_and_sidecar(tmp_path):
    rng = np.random.default_rng(7)
    data = rng.integers(0, 256, 3 * fpr.BLOCK + 123, dtype=np.uint8).tobytes()
    p = _write(tmp_path / "rec.tif", data)
    base = fpr.input_checksum(p)
    assert fpr.input_checksum(p) == base  # stable
    st = p.stat()

    def changed(new: bytes) -> str:
        _write(p, new)
        os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))  # same mtime: content must tell
        return fpr.input_checksum(p)

    flip = bytearray(data)
    flip[10] ^= 1
    assert changed(bytes(flip)) != base  # head
    flip = bytearray(data)
    flip[-10] ^= 1
    assert changed(bytes(flip)) != base  # tail
    assert changed(data + b"\0") != base  # size
    assert changed(data) == base
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 1))
    assert fpr.input_checksum(p) != base  # mtime (edits in the middle)
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))
    (tmp_path / "rec.json").write_text('{"um_per_px": 0.5, "fps": 100}')
    assert fpr.input_checksum(p) != base  # the calibration sidecar changes results


def test_input_checksum_of_a_frame_folder(tmp_path):
    d = tmp_path / "frames"
    d.mkdir()
    for i in range(3):
        _write(d / f"f{i:03d}.png", bytes([i]) * 100)
    base = fpr.input_checksum(d)
    _write(d / "f003.png", b"x")
    assert fpr.input_checksum(d) != base
    with pytest.raises(FileNotFoundError):
        fpr.input_checksum(tmp_path / "missing.avi")


def test_settings_hash_is_canonical():
    a = fpr.settings_hash({"b": 1.0, "a": [1, 2], "c": float("nan")})
    b = fpr.settings_hash({"a": (1, 2), "c": None, "b": 1.0})
    assert a == b
    assert fpr.settings_hash({"b": 1.5, "a": [1, 2], "c": None}) != a


def test_marker_round_trip_needs_the_output_folder(tmp_path):
    fp = "ab" * 32
    assert not fpr.is_done(tmp_path, "x/rec", fp)
    fpr.write_marker(tmp_path, "x/rec", fp, {"frames": 5, "finished": time.time()})
    assert not fpr.is_done(tmp_path, "x/rec", fp)  # marker without outputs: not done
    (tmp_path / "x" / "rec").mkdir(parents=True)
    assert fpr.is_done(tmp_path, "x/rec", fp)
    assert not fpr.is_done(tmp_path, "x/rec", "cd" * 32)
    assert fpr.read_marker(tmp_path, "x/rec")["frames"] == 5
    fpr.clear_marker(tmp_path, "x/rec")
    fpr.clear_marker(tmp_path, "x/rec")  # twice is fine
    assert not fpr.is_done(tmp_path, "x/rec", fp)


def test_open_client_connects_to_a_running_scheduler(client):
    from rbcvision.batch.tasks import describe_client

    address = client.scheduler.address
    with open_client(address) as external:
        info = describe_client(external)
        assert info == {"kind": "external", "address": address, "workers": 2, "threads": 2}
        outcomes = map_tasks(square_or_fail, [2, 3], client=external)
    assert [o.value for o in outcomes] == [4, 9]
    assert describe_client(client)["kind"] == "LocalCluster"
    assert describe_client(None)["kind"] == SYNC


def test_open_client_from_a_scheduler_file(tmp_path):
    from distributed import LocalCluster

    sched = tmp_path / "scheduler.json"
    with LocalCluster(n_workers=1, processes=False, dashboard_address="127.0.0.1:0",
                      scheduler_kwargs={"scheduler_file": str(sched)}), \
            open_client(str(sched)) as c:
        assert [o.value for o in map_tasks(square_or_fail, [4], client=c)] == [16]


def test_a_result_lost_with_its_worker_is_waited_for_not_failed(monkeypatch):
    # distributed reports a finished task, then its worker dies before the result
    # is fetched: the future turns "lost" and the scheduler computes it again
    import distributed

    from rbcvision.batch import tasks

    class FakeFuture:
        def __init__(self, key, states):
            self.key, self.states = key, list(states)

        @property
        def status(self):
            return self.states[0]

        def result(self):
            return (self.key, 0.1, "w")

        def release(self):
            pass

    class FakeCompleted:   # yields each future when "done"; add() queues it again
        def __init__(self, futures):
            self.queue = list(futures)

        def __iter__(self):
            while self.queue:
                f = self.queue.pop(0)
                yield f
                if len(f.states) > 1:
                    f.states.pop(0)   # later: computed again

        def add(self, f):
            self.queue.append(f)

    class FakeClient:
        def __init__(self, plan):
            self.plan = plan

        def submit(self, call, fn, item, *, key, retries, pure):
            return FakeFuture(item, self.plan[item])

        def cancel(self, futures):
            pass

    monkeypatch.setattr(distributed, "as_completed", FakeCompleted)
    plan = {"a": ["finished"], "b": ["lost", "finished"], "c": ["lost"] * 10}
    out = {o.item: o for o in tasks._run_dask(FakeClient(plan), None, list(plan), 0)}
    assert out["a"].ok and out["b"].ok and out["b"].value == "b"
    assert not out["c"].ok and out["c"].error == "task lost"   # gives up after a few
