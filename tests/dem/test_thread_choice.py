"""The measured choice between one thread and several (dem_link.simulation._ThreadChoice).

The choice is fed scripted timings, so every test is deterministic: the plan of
slices (warm-ups, probes, slices) and the rules that flip the choice.
"""

from dem_link.simulation import THREAD_PROBE, THREAD_SLICE, THREAD_WARM, _ThreadChoice


def run(choice, per_step):
    """One slice: its plan, recorded with ``per_step[parallel]`` when timed."""
    parallel, steps, timed = choice.next()
    if timed:
        choice.record(parallel, per_step[parallel])
    return parallel, steps, timed


def test_start_probes_one_thread_then_threads_after_untimed_warm_ups():
    c = _ThreadChoice()
    times = {True: 1.0, False: 2.0}
    plan = [run(c, times) for _ in range(7)]
    assert plan == [(False, THREAD_WARM, False), (False, THREAD_PROBE, True), (True, THREAD_WARM, False)] + [
        (True, THREAD_PROBE, True)] * c.KEEP + [(True, THREAD_SLICE, True)]
    assert c.choice is True


def test_one_thread_wins_when_faster_and_threads_are_tried_again_later():
    c = _ThreadChoice()
    times = {True: 3.0, False: 2.0}
    plan = [run(c, times) for _ in range(6 + 2 + c.FIRST_WAIT)]
    assert c.choice is False
    slices = [p for p in plan[6:] if p[2]]  # after the trials (2 warm-ups, 1 + KEEP probes)
    # one-thread slices, then one probe of the threads after FIRST_WAIT slices
    assert slices[:c.FIRST_WAIT - 1] == [(False, THREAD_SLICE, True)] * (c.FIRST_WAIT - 1)
    assert slices[c.FIRST_WAIT - 1] == (True, THREAD_PROBE, True)
    # the threads lost again: the next probe waits twice as long
    assert c.wait == 2 * c.FIRST_WAIT


def test_one_interrupted_slice_does_not_flip_but_a_lasting_slowdown_does():
    c = _ThreadChoice()
    times = {True: 1.0, False: 2.0}
    while not (c.per_step[True] and c.per_step[False]):
        run(c, times)
    for k in range(c.KEEP):
        # the parallel slices become slower than one thread: the choice holds
        # while an earlier fast one is among the last KEEP
        assert c.choice is True, k
        while not run(c, {True: 5.0, False: 2.0})[2]:
            pass
    assert c.choice is False
