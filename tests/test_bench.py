"""The simulated bench itself: one physics however it is stepped, chunks that end where an
event is due, and a source that answers while the oscillator integrates."""

import threading

import numpy as np
import pytest

from sphbench.sim.twins.bench import BenchParams, SimulatedBench, profile_overrides


def lab_bench(chunk: float, seed: int = 3) -> SimulatedBench:
    """The noisiest profile: drive noise, a wandering rate and a temperature swing."""
    values = profile_overrides("lab") | {"chunk": str(chunk), "thermal.period_s": "3600"}
    b = SimulatedBench(BenchParams().with_overrides(values), seed)
    b.set_drive(0.08, 2.0, True)
    return b


def passages_to(b: SimulatedBench, t: float) -> np.ndarray:
    while b.t < t:
        b.advance()
    gt = b.ground_truth()
    return gt[gt[:, 0] < t, 0]


def test_the_bench_is_the_same_bench_whatever_its_step():
    # the noises hold a value per 0.5 s cell of simulated time, not per chunk: a run stepped
    # 30 s at a time (--speed max) is the run stepped 0.5 s at a time, passage for passage
    short, long_, odd = (passages_to(lab_bench(c), 900.0) for c in (0.5, 30.0, 7.3))
    assert short.size == long_.size == odd.size > 3800
    assert np.abs(long_ - short).max() < 1e-9
    assert np.abs(odd - short).max() < 1e-9
    # and the noise is there: another seed is another run
    other = passages_to(lab_bench(30.0, seed=4), 900.0)
    assert np.abs(other[:100] - short[:100]).max() > 1e-7


def test_the_noise_is_drawn_per_cell_not_per_chunk():
    b = lab_bench(30.0)
    b.advance()
    cells, drive, _ = b._cells(0.0, 30.0)
    assert cells.size == 60 and np.allclose(np.diff(cells), 0.5)
    assert drive.std() == pytest.approx(5e-5, rel=0.4)


def test_a_chunk_ends_where_an_event_is_due_and_a_block_lasts_its_time():
    b = lab_bench(30.0)
    b.break_at([100.0])
    ends = []
    while b.t < 100.0:
        b.advance()
        ends.append(b.t)
    assert ends == [30.0, 60.0, 90.0, 100.0]
    b.block_until(120.0)  # the crank jams at 100 s for 20 s
    b.advance()
    assert b.t == 120.0  # not the 130 s a whole chunk would have frozen
    b.advance()
    t = b.ground_truth()[:, 0]
    assert not np.any((t > 100.0) & (t < 120.0)) and np.any(t > 120.0)


def test_the_source_answers_while_the_bench_integrates():
    b = lab_bench(30.0)
    started, release = threading.Event(), threading.Event()
    real_run = b.oscillator.run

    def slow_run(*args, **kwargs):
        started.set()
        release.wait()
        return real_run(*args, **kwargs)

    b.oscillator.run = slow_run
    stepping = threading.Thread(target=b.advance)
    stepping.start()
    assert started.wait(30)
    answers = []
    reader = threading.Thread(target=lambda: answers.append(
        (b.terminal_voltage(), b.set_drive(0.09), b.encoder_counts(np.array([0.0])))))
    reader.start()
    reader.join(30)
    # the reading came back while the chunk was still integrating
    assert answers and not release.is_set()
    assert answers[0][0] == pytest.approx(0.125, abs=0.01)
    release.set()
    stepping.join(30)
    assert b.t == 30.0 and b.setpoint == 0.09


def test_every_fault_time_of_either_twin_is_a_chunk_end():
    from sphbench.commands.simfaults import parse_fault_spec

    faults = parse_fault_spec("block@200,reset@100,keithley-error@150,keithley-drop@160,"
                              "keithley-timeout@170,noise@120,vanish@400,sensor-silent@50,"
                              "unplug@300")
    ends = sorted(faults.event_times())
    silent_end = 50 + faults.counter.sensor_silent_s
    assert ends == sorted([50.0, 100.0, 120.0, 150.0, 160.0, 170.0, 200.0, 300.0, 400.0,
                           silent_end])
