"""skelpipe.threads: order, bounded queues, errors re-raised in the caller, early stop."""

from __future__ import annotations

import threading
import time

import pytest

from skelpipe.threads import Sink, prefetch


def test_prefetch_keeps_order_and_stays_bounded():
    made = []

    def items():
        for i in range(50):
            made.append(i)
            yield i

    got = []
    for x in prefetch(items(), depth=3):
        time.sleep(0.001)
        assert len(made) - len(got) <= 3 + 2          # queue + the item in hand + the one being put
        got.append(x)
    assert got == list(range(50))


def test_prefetch_reraises_the_producers_error():
    def items():
        yield 1
        raise ValueError("bad frame 2")

    with pytest.raises(ValueError, match="bad frame 2"):
        list(prefetch(items()))


def test_prefetch_stops_and_closes_the_producer_when_the_consumer_stops():
    closed = threading.Event()

    def items():
        try:
            i = 0
            while True:
                yield i
                i += 1
        finally:
            closed.set()

    for x in prefetch(items(), depth=2):
        if x == 3:
            break
    assert closed.wait(2.0)


def test_sink_consumes_in_order_and_close_waits():
    seen = []
    with Sink(lambda x: (time.sleep(0.001), seen.append(x)), depth=2) as sink:
        for i in range(30):
            sink.put(i)
    assert seen == list(range(30))


def test_sink_error_reaches_the_caller():
    def consume(x):
        if x == 5:
            raise RuntimeError("encoder failed at 5")

    sink = Sink(consume, depth=2)
    with pytest.raises(RuntimeError, match="encoder failed at 5"):
        for i in range(100):
            sink.put(i)
        sink.close()


def test_sink_cancel_returns_without_draining():
    seen = []
    sink = Sink(lambda x: (time.sleep(0.2), seen.append(x)), depth=1)
    sink.put(0)
    sink.put(1)                                # queued while 0 is consumed
    sink.cancel()
    assert seen in ([0], [])                   # the queued item is dropped, not consumed


def test_an_encode_error_in_the_writer_thread_fails_the_commit_and_leaves_nothing(tmp_path):
    import numpy as np

    from skelpipe.dataset.work import Dataset
    from skelpipe.keypoints import empty, to_flat
    from skelpipe.synthetic import HEIGHT, STATE_NAMES, WIDTH, synthetic_spec

    ds = Dataset.create_or_open(tmp_path / "ds", synthetic_spec())
    writer = ds.writer("ep", "id")
    vectors = {"observation.keypoints": to_flat(empty(1)[0]), "observation.state": np.zeros(len(STATE_NAMES))}
    with pytest.raises(Exception):
        with writer:
            writer.add_image(np.zeros((HEIGHT, WIDTH, 3), np.uint8))
            writer.add_image(np.zeros((HEIGHT + 2, WIDTH, 3), np.uint8))     # wrong size: fails in the thread
            for _ in range(2):
                writer.add_vectors(vectors)
    assert not writer.tmp.exists() and ds.record("ep") is None


@pytest.mark.parametrize("commit", [True, False])
def test_a_finished_episode_writer_is_freed_without_the_garbage_collector(tmp_path, commit):
    """A writer's encoder thread runs the writer's own bound method; once the episode is committed
    or aborted nothing may tie the two in a cycle, or the video encoder's native buffers (1.3 MB
    per episode) wait for a full collection and a worker's RSS climbs with every recording."""
    import gc
    import weakref

    import numpy as np

    from skelpipe.dataset.work import Dataset
    from skelpipe.keypoints import empty, to_flat
    from skelpipe.synthetic import HEIGHT, STATE_NAMES, WIDTH, synthetic_spec

    ds = Dataset.create_or_open(tmp_path / "ds", synthetic_spec())
    writer = ds.writer("ep", "id")
    for _ in range(3):
        writer.add_frame({"observation.images.rgb": np.zeros((HEIGHT, WIDTH, 3), np.uint8),
                          "observation.keypoints": to_flat(empty(1)[0]),
                          "observation.state": np.zeros(len(STATE_NAMES))})
    writer.commit() if commit else writer.abort()
    refs = [weakref.ref(writer), weakref.ref(writer._video)]
    gc.disable()
    try:
        del writer
        assert [r() for r in refs] == [None, None]
    finally:
        gc.enable()
    assert (ds.record("ep") is not None) == commit


def test_gil_switch_interval_applies_inside_and_is_restored_even_on_error():
    import sys

    from skelpipe.threads import gil_switch_interval

    before = sys.getswitchinterval()
    with pytest.raises(RuntimeError):
        with gil_switch_interval(0.0005):
            assert sys.getswitchinterval() == pytest.approx(0.0005)
            raise RuntimeError("stage failed")
    assert sys.getswitchinterval() == before
