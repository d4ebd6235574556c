"""DemonstrationSet: round trip, validation, recording, and every kind of bad file."""

import json

import pytest
import torch
from safetensors.torch import load_file, save_file
from tensordict import TensorDict

from torchrl_flair.data import DemonstrationFormatError, DemonstrationSet
from torchrl_flair.envs import make_env


def make_demo(r=3, t=7, d=4, a=1, strategy=None, weights=None):
    td = TensorDict(
        {
            "observation": torch.randn(r, t, d),
            "action": torch.randn(r, t, a),
            "next": {
                "observation": torch.randn(r, t, d),
                "done": torch.zeros(r, t, 1, dtype=torch.bool),
                "reward": torch.randn(r, t, 1),
            },
        },
        batch_size=[r, t],
    )
    if strategy is not None:
        td["strategy"] = torch.full((r, t), strategy, dtype=torch.int64)
    if weights is not None:
        td["mixture_weights"] = torch.tensor(weights).expand(r, t, len(weights)).clone()
    return td


@pytest.fixture
def demo_set():
    return DemonstrationSet(
        [make_demo(strategy=0), make_demo(weights=[0.25, 0.75]), make_demo(r=2)],
        env_name="InvertedPendulum",
        horizon=7,
        metadata={"how": "test", "seed": 1},
        info=[{"style": "a"}, {}, {"x": [1, 2]}],
    )


def test_round_trip_is_exact(tmp_path, demo_set):
    demo_set.save(tmp_path / "set")
    loaded = DemonstrationSet.load(tmp_path / "set", env="InvertedPendulum")
    assert loaded.equals(demo_set)
    assert loaded[1]["mixture_weights"].shape == (3, 7, 2)
    assert loaded.info[2] == {"x": [1, 2]}
    assert loaded.metadata == {"how": "test", "seed": 1}


def test_sequence_protocol(demo_set):
    assert len(demo_set) == 3
    assert [d.batch_size[0] for d in demo_set] == [3, 3, 2]
    sub = demo_set[1:]
    assert isinstance(sub, DemonstrationSet) and len(sub) == 2 and sub.info[1] == {"x": [1, 2]}
    assert demo_set.states(0).shape == (21, 4)
    assert demo_set.returns(0).shape == (3,)
    assert demo_set.obs_dim == 4 and demo_set.action_dim == 1


def test_ground_truth_is_stored_compactly(tmp_path, demo_set):
    demo_set.save(tmp_path / "set")
    meta = json.loads((tmp_path / "set" / "meta.json").read_text())
    assert meta["version"] == 1
    assert meta["demos"][1]["fields"]["mixture_weights"] == {
        "dtype": "float32",
        "shape": [2],
        "broadcast": True,
    }


def test_save_refuses_to_overwrite_and_is_atomic(tmp_path, demo_set):
    path = demo_set.save(tmp_path / "set")
    with pytest.raises(FileExistsError):
        demo_set.save(path)
    demo_set[1:].save(path, overwrite=True)
    assert len(DemonstrationSet.load(path)) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["set"]  # no temp leftovers


def test_record_from_env():
    env = make_env("InvertedPendulum", num_envs=2, seed=0)
    demos = DemonstrationSet.record(
        env,
        [None, None],
        repeats=3,
        horizon=25,
        ground_truth=[{"strategy": 0}, {"mixture_weights": [0.5, 0.5]}],
    )
    assert len(demos) == 2 and demos.env_name == "InvertedPendulum"
    assert demos[0].shape == (3, 25) and demos[0]["strategy"].unique().tolist() == [0]
    assert demos[0]["next", "done"][:, -1].all()
    # the next observation of step t is the observation of step t+1
    d = demos[0]
    torch.testing.assert_close(d["next", "observation"][:, :-1], d["observation"][:, 1:])


def test_append_validates_and_changes_nothing(demo_set):
    bad = make_demo()
    bad["observation"][0, 0, 0] = float("nan")
    with pytest.raises(DemonstrationFormatError, match="'observation'.*NaN"):
        demo_set.append(bad)
    with pytest.raises(DemonstrationFormatError, match="dim 5 does not match"):
        demo_set.append(make_demo(d=5))
    with pytest.raises(DemonstrationFormatError, match="horizon"):
        demo_set.append(make_demo(t=8))
    assert len(demo_set) == 3


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda td: td.exclude("action"), "'action': missing"),
        (lambda td: td.set(("next", "done"), torch.zeros(3, 7, 1)), "dtype must be bool"),
        (lambda td: td.set("action", torch.ones(3, 7, 1, dtype=torch.int64)), "floating"),
        (lambda td: td.set("strategy", torch.full((3, 7), -1)), "strategy ids"),
        (lambda td: td.set("mixture_weights", torch.full((3, 7, 2), 0.6)), "sum to 1"),
        (
            lambda td: td.set("mixture_weights", torch.tensor([1.5, -0.5]).expand(3, 7, 2)),
            r"\[0, 1\]",
        ),
        (lambda td: td.set(("next", "observation"), torch.zeros(3, 7, 3)), "observation dim"),
    ],
)
def test_invalid_demos_rejected(mutate, match):
    with pytest.raises(DemonstrationFormatError, match=match):
        DemonstrationSet([mutate(make_demo())])


def test_wrong_batch_dims():
    td = make_demo()[0]  # [T] only
    with pytest.raises(DemonstrationFormatError, match=r"\[R, T\]"):
        DemonstrationSet([td])


# -- bad files -------------------------------------------------------------------------------
@pytest.fixture
def saved(tmp_path, demo_set):
    return demo_set.save(tmp_path / "set")


def _edit_meta(path, fn):
    meta = json.loads((path / "meta.json").read_text())
    fn(meta)
    (path / "meta.json").write_text(json.dumps(meta))


def test_missing_folder_and_files(tmp_path, saved):
    with pytest.raises(FileNotFoundError):
        DemonstrationSet.load(tmp_path / "nope")
    (saved / "tensors.safetensors").unlink()
    with pytest.raises(DemonstrationFormatError, match="tensors.safetensors missing"):
        DemonstrationSet.load(saved)


def test_corrupt_json(saved):
    (saved / "meta.json").write_text("{not json")
    with pytest.raises(DemonstrationFormatError, match="meta.json: not valid JSON"):
        DemonstrationSet.load(saved)


def test_newer_version_and_wrong_format(saved):
    _edit_meta(saved, lambda m: m.update(version=99))
    with pytest.raises(DemonstrationFormatError, match="version 99 is newer"):
        DemonstrationSet.load(saved)
    _edit_meta(saved, lambda m: m.update(version=1, format="something else"))
    with pytest.raises(DemonstrationFormatError, match="field 'format'"):
        DemonstrationSet.load(saved)


def test_truncated_tensor_file(saved):
    f = saved / "tensors.safetensors"
    f.write_bytes(f.read_bytes()[:200])
    with pytest.raises(DemonstrationFormatError, match="corrupt safetensors"):
        DemonstrationSet.load(saved)


def test_garbage_tensor_file(saved):
    (saved / "tensors.safetensors").write_bytes(b"\x00" * 64)
    with pytest.raises(DemonstrationFormatError, match="tensors.safetensors"):
        DemonstrationSet.load(saved)


def test_nan_in_file_names_file_and_field(saved):
    f = saved / "tensors.safetensors"
    tensors = load_file(f)
    tensors["1/next.observation"][0, 3, 2] = float("nan")
    save_file(tensors, f)
    with pytest.raises(DemonstrationFormatError) as err:
        DemonstrationSet.load(saved)
    assert "tensors.safetensors demonstration 1" in str(err.value)
    assert "'next.observation'" in str(err.value) and "NaN" in str(err.value)


def test_shape_and_dtype_disagree_with_meta(saved):
    f = saved / "tensors.safetensors"
    tensors = load_file(f)
    tensors["0/action"] = tensors["0/action"].double()
    save_file(tensors, f)
    with pytest.raises(DemonstrationFormatError, match="'action' has dtype torch.float64"):
        DemonstrationSet.load(saved)


def test_inconsistent_batch_shapes(saved):
    def fn(m):
        m["demos"][0]["batch_size"] = [3, 6]

    _edit_meta(saved, fn)
    with pytest.raises(DemonstrationFormatError, match="demonstration 0"):
        DemonstrationSet.load(saved)


def test_extra_tensor_is_refused(saved):
    f = saved / "tensors.safetensors"
    tensors = load_file(f)
    tensors["7/observation"] = torch.zeros(1)
    save_file(tensors, f)
    with pytest.raises(DemonstrationFormatError, match="not described"):
        DemonstrationSet.load(saved)


def test_env_dims_checked_on_load(saved):
    with pytest.raises(DemonstrationFormatError, match="does not match the env's 8"):
        DemonstrationSet.load(saved, env="LunarLanderContinuous")
