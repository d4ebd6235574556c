"""import_reference_pickle: the authors' format, and files that must be refused."""

import os
import pickle

import numpy as np
import pytest
import torch

from torchrl_flair.data import DemonstrationFormatError, import_reference_pickle


def reference_records(n=3, r=3, t=10, d=8, a=2, squeeze_axis=True, seed=0):
    """What ``LunarLander10skills500.pkl`` holds: a list of dicts of float32 arrays."""
    rng = np.random.default_rng(seed)
    recs = []
    for _ in range(n):
        act_shape = (r * t, 1, a) if squeeze_axis else (r * t, a)
        recs.append(
            {
                "observations": rng.normal(size=(r * t, d)).astype(np.float32),
                "actions": rng.uniform(-1, 1, size=act_shape).astype(np.float32),
            }
        )
    return recs


@pytest.mark.parametrize("protocol", [2, 3, 4, 5])
def test_reads_reference_format(tmp_path, protocol):
    recs = reference_records()
    f = tmp_path / "skills.pkl"
    f.write_bytes(pickle.dumps(recs, protocol=protocol))
    demos = import_reference_pickle(
        f, horizon=10, repeats=3, env_name="LunarLanderContinuous", strategy_from_index=True
    )
    assert len(demos) == 3 and demos.horizon == 10 and demos.env_name == "LunarLanderContinuous"
    d = demos[1]
    assert d.shape == (3, 10)
    np.testing.assert_array_equal(
        d["observation"].numpy(), recs[1]["observations"].reshape(3, 10, 8)
    )
    np.testing.assert_array_equal(d["action"].numpy(), recs[1]["actions"][:, 0].reshape(3, 10, 2))
    # next state: shifted within a trajectory, zeros at the end (the reference's padding)
    torch.testing.assert_close(d["next", "observation"][:, :-1], d["observation"][:, 1:])
    assert (d["next", "observation"][:, -1] == 0).all()
    assert d["next", "done"][:, -1].all() and not d["next", "done"][:, :-1].any()
    assert d["strategy"].unique().tolist() == [1]


def test_repeat_last_and_unsqueezed_actions(tmp_path):
    f = tmp_path / "x.pkl"
    f.write_bytes(pickle.dumps(reference_records(n=1, squeeze_axis=False)))
    d = import_reference_pickle(f, horizon=10, repeats=3, last_next_observation="repeat")[0]
    torch.testing.assert_close(d["next", "observation"][:, -1], d["observation"][:, -1])
    assert "strategy" not in d


def test_round_trips_through_our_format(tmp_path):
    f = tmp_path / "x.pkl"
    f.write_bytes(pickle.dumps(reference_records()))
    demos = import_reference_pickle(f, horizon=10, repeats=3)
    demos.save(tmp_path / "ours")
    from torchrl_flair.data import DemonstrationSet

    assert DemonstrationSet.load(tmp_path / "ours").equals(demos)


class _Evil:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_malicious_pickle_is_refused_without_running(tmp_path):
    marker = tmp_path / "pwned"
    recs = reference_records(n=1)
    recs[0]["observations"] = _Evil(marker)
    f = tmp_path / "evil.pkl"
    f.write_bytes(pickle.dumps(recs))
    with pytest.raises(DemonstrationFormatError, match="refused to load global .*system"):
        import_reference_pickle(f, horizon=10, repeats=3)
    assert not marker.exists()


@pytest.mark.parametrize(
    "target", [("builtins", "eval"), ("subprocess", "Popen"), ("numpy", "load")]
)
def test_other_globals_refused(tmp_path, target):
    # a hand-written GLOBAL opcode stream: c<module>\n<name>\n ... that would be called
    payload = f"c{target[0]}\n{target[1]}\n(S'1'\ntR.".encode()
    f = tmp_path / "g.pkl"
    f.write_bytes(payload)
    with pytest.raises(DemonstrationFormatError, match="refused"):
        import_reference_pickle(f, horizon=1, repeats=1)


def test_object_arrays_refused(tmp_path):
    recs = reference_records(n=1)
    recs[0]["observations"] = np.array([{"a": 1}] * 30, dtype=object)
    f = tmp_path / "o.pkl"
    f.write_bytes(pickle.dumps(recs))
    with pytest.raises(DemonstrationFormatError):
        import_reference_pickle(f, horizon=10, repeats=3)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: b"not a pickle at all", "not a readable pickle"),
        (lambda: pickle.dumps(reference_records())[:50], "not a readable pickle"),
        (lambda: pickle.dumps({"a": 1}), "'observations' missing"),
        (lambda: pickle.dumps(42), "list of dicts"),
        (lambda: pickle.dumps([]), "list of dicts"),
        (lambda: pickle.dumps([{"observations": [1, 2], "actions": [1]}]), "numpy array"),
    ],
)
def test_malformed_files(tmp_path, make, match):
    f = tmp_path / "bad.pkl"
    f.write_bytes(make())
    with pytest.raises(DemonstrationFormatError, match=match):
        import_reference_pickle(f, horizon=10, repeats=3)


def test_wrong_length_names_field(tmp_path):
    f = tmp_path / "x.pkl"
    f.write_bytes(pickle.dumps(reference_records(t=9)))
    with pytest.raises(DemonstrationFormatError, match="demonstration 0: field 'observations'"):
        import_reference_pickle(f, horizon=10, repeats=3)


def test_nan_and_env_dims(tmp_path):
    recs = reference_records()
    recs[2]["actions"][4, 0, 1] = np.nan
    f = tmp_path / "x.pkl"
    f.write_bytes(pickle.dumps(recs))
    with pytest.raises(DemonstrationFormatError, match="demonstration 2: field 'actions'.*NaN"):
        import_reference_pickle(f, horizon=10, repeats=3)
    f.write_bytes(pickle.dumps(reference_records()))
    with pytest.raises(DemonstrationFormatError, match="env's 4"):
        import_reference_pickle(f, horizon=10, repeats=3, env_name="InvertedPendulum")
