"""Stored task results are data: they round-trip exactly and loading runs no code."""

import io
import json
import pickle

import numpy as np
import pytest

from vsgym.envs.evaluation import EpisodeLog
from vsgym.taskstore import Unstorable, dump_result, load_result


def _same(a, b):
    assert type(a) is type(b)
    if isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(a, b)
    elif isinstance(a, dict):
        assert list(a) == list(b)
        for k in a:
            _same(a[k], b[k])
    elif isinstance(a, list | tuple):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            _same(x, y)
    elif isinstance(a, float) and np.isnan(a):
        assert np.isnan(b)
    elif hasattr(a, "__dataclass_fields__"):
        for name in a.__dataclass_fields__:
            _same(getattr(a, name), getattr(b, name))
    else:
        assert a == b


def test_results_round_trip_exactly(tmp_path):
    log = EpisodeLog(3, True, "success", 2, np.ones((3, 2)), np.zeros((3, 4, 2)),
                     np.zeros((4, 2)), np.array([300.0, 310.5, 320.25]),
                     detection_error_px=float("nan"), margin=None)  # fmt: skip
    result = (
        [log, log],
        {"a": np.arange(5, dtype=np.int32), 7: (np.float64(1.5), np.bool_(True)), "n": None},
        [float("inf"), -0.0, 2**70, "text", [np.array([[1.0, np.nan]])]],
    )
    path = tmp_path / "r.npz"
    dump_result(result, path)
    _same(load_result(path), result)


def test_a_result_that_is_not_data_is_refused_and_nothing_written(tmp_path):
    for bad in (object(), np.array([object()]), {"f": len}):
        with pytest.raises(Unstorable):
            dump_result(bad, tmp_path / "x.npz")
    assert not (tmp_path / "x.npz").exists()


def test_loading_a_planted_file_runs_no_code(tmp_path):
    # a pickled object array inside the .npz: np.load refuses it (allow_pickle=False)
    buf = io.BytesIO()
    np.savez(buf, __json__=np.frombuffer(b'{"__array__": 0}', np.uint8),
             a0=np.array([print], dtype=object))  # fmt: skip
    planted = tmp_path / "planted.npz"
    planted.write_bytes(buf.getvalue())
    with pytest.raises(ValueError, match="allow_pickle"):
        load_result(planted)
    # a "dataclass" that names a callable outside vsgym: refused before any import
    for name in ("os:system", "vsgym.io:write_json", "builtins:eval"):
        doc = {"__dataclass__": name, "fields": {}}
        buf = io.BytesIO()
        np.savez(buf, __json__=np.frombuffer(json.dumps(doc).encode(), np.uint8))
        planted.write_bytes(buf.getvalue())
        with pytest.raises(ValueError, match="not a vsgym dataclass"):
            load_result(planted)
    # and a pickle is no stored result at all
    planted.write_bytes(pickle.dumps({"x": 1}))
    with pytest.raises(ValueError):
        load_result(planted)
