"""The run file's two readers apply one set of rules: read_run (the whole file) and RunTail
(what was appended, for the dashboard) refuse the same files, fill in the same columns of
older files, and read the same tables, the encoder's heartbeats and samples included."""

import h5py
import numpy as np
import pytest

from sphbench.ground.errors import RunFileError
from sphbench.runfile import RunTail, RunWriter, read_run

from support.synthetic import F, passages, write_run


def test_both_readers_refuse_a_file_without_a_counter_frequency(tmp_path):
    path = write_run(tmp_path / "r.h5", passages(100))
    with h5py.File(path, "a") as f:
        del f["counter"].attrs["frequency_hz"]
    with pytest.raises(RunFileError, match="frequency_hz"):
        read_run(path)
    with pytest.raises(RunFileError, match="frequency_hz"):
        RunTail(path).poll()


def test_both_readers_fill_in_the_settle_and_position_of_older_files(tmp_path):
    path = write_run(tmp_path / "r.h5", passages(100), segments=[(0, 5000, 0.08, 100)])
    with h5py.File(path, "a") as f:
        del f["segments/settle_tick"], f["segments/position"]
    whole = read_run(path).segments
    tail = RunTail(path).poll().new["segments"]
    assert list(whole["settle_tick"]) == list(tail["settle_tick"]) == [0]
    assert list(whole["position"]) == list(tail["position"]) == [""]


def test_both_readers_read_the_heartbeats_and_the_position_samples(tmp_path):
    path = tmp_path / "enc.h5"
    w = RunWriter(path)
    w.set_attrs("counter", frequency_hz=F)
    for k, t in enumerate(passages(50)):
        w.append("counter", ticks=int(t), seq=k, host_time=0.0, session=0)
    for k in range(1, 6):
        w.append("counter/heartbeat", ticks=k * 32768, position=17800 * k, host_time=0.0,
                 session=0)
    w.append("counter/position", ticks=70000, position=4096 * 64, host_time=0.0, session=0)
    w.close("complete", "test")
    run = read_run(path)
    assert list(run.heartbeats["position"]) == [17800 * k for k in range(1, 6)]
    assert list(run.positions["ticks"]) == [70000]
    frames = run.frames()
    assert list(frames["counter/heartbeat"]["time_s"]) == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert list(frames["counter/position"].columns[:2]) == ["ticks", "time_s"]
    new = RunTail(path).poll().new
    assert np.array_equal(new["counter/heartbeat"]["position"], run.heartbeats["position"])
    assert np.array_equal(new["counter/position"]["ticks"], run.positions["ticks"])


def test_a_block_of_columns_is_the_same_rows(tmp_path):
    """RunWriter.append_columns: a block after single rows, in order; a block whose columns
    are not the schema's, or of unequal lengths, refused at once."""
    from sphbench.runfile.schema import SchemaError

    w = RunWriter(tmp_path / "b.h5")
    w.append("counter", ticks=5, seq=0, host_time=0.0, session=0)
    w.append_columns("counter", ticks=np.array([7, 9]), seq=[1, 2], host_time=[0.0, 0.0],
                     session=[0, 0])
    w.append("counter", ticks=11, seq=3, host_time=0.0, session=0)
    assert w.last_value("counter", "ticks") == 11
    with pytest.raises(SchemaError, match="schema"):
        w.append_columns("counter", ticks=[1], seq=[1])
    with pytest.raises(SchemaError, match="lengths"):
        w.append_columns("counter", ticks=[1, 2], seq=[1], host_time=[0.0], session=[0])
    w.close("complete", "test")
    assert list(read_run(tmp_path / "b.h5").ticks) == [5, 7, 9, 11]
