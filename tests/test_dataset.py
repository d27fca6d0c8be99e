"""Loading local OGBench datasets: validation gives one-line DatasetErrors that say how to fix them."""
from __future__ import annotations

import shutil
from pathlib import Path

import gymnasium
import numpy as np
import pytest

from coghp_core.data import dataset
from coghp_core.errors import DatasetError

NAV = "pointmaze-medium-navigate-v0"


@pytest.fixture
def nav_dir(tiny_pointmaze: Path, tmp_path: Path) -> Path:
    """A private copy of the shared tiny dataset, safe to damage."""
    out = tmp_path / "copy"
    shutil.copytree(tiny_pointmaze, out)
    return out


def _arrays(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        return {key: data[key] for key in data.files}


def _expect_error(directory: Path, *fragments: str) -> str:
    with pytest.raises(DatasetError) as exc:
        dataset.load(NAV, directory)
    message = str(exc.value)
    assert "\n" not in message
    assert f"coghp datagen --env {NAV} --out {directory}" in message
    for fragment in fragments:
        assert fragment in message, message
    return message


def test_load_returns_env_and_regular_datasets(tiny_pointmaze: Path) -> None:
    env, train, val = dataset.load(NAV, tiny_pointmaze)
    assert isinstance(env.unwrapped, gymnasium.Env) and env.observation_space.shape == (2,)
    assert train["observations"].shape == train["next_observations"].shape == (6 * 1000, 2)
    assert val["observations"].shape == (1000, 2)
    # next_observations really are the following states of the same episode.
    raw = _arrays(tiny_pointmaze / f"{NAV}.npz")["observations"]
    assert np.array_equal(train["next_observations"][:1000], raw[1:1001])
    env.close()


def test_load_passes_kwargs_to_ogbench(tiny_pointmaze: Path) -> None:
    env, train, _ = dataset.load(NAV, tiny_pointmaze, compact_dataset=True, add_info=True)
    assert "valids" in train and "next_observations" not in train
    assert train["qpos"].shape == (6 * 1001, 2)
    env.close()


def test_paths(tmp_path: Path) -> None:
    assert dataset.dataset_path(NAV, tmp_path) == tmp_path / f"{NAV}.npz"
    assert dataset.dataset_path(NAV, tmp_path, val=True) == tmp_path / f"{NAV}-val.npz"
    # OGBench's single-task and oracle-rep variants read the plain dataset's files.
    single = "pointmaze-medium-navigate-singletask-task1-v0"
    assert dataset.dataset_path(single, tmp_path) == tmp_path / f"{NAV}.npz"
    assert dataset.dataset_path("pointmaze-medium-navigate-oraclerep-v0", tmp_path) == tmp_path / f"{NAV}.npz"


@pytest.mark.parametrize("missing", [f"{NAV}.npz", f"{NAV}-val.npz"])
def test_missing_file_names_datagen_command(nav_dir: Path, missing: str) -> None:
    (nav_dir / missing).unlink()
    message = _expect_error(nav_dir, str(nav_dir / missing), "not found")
    assert message.count("coghp datagen") == 1


def test_missing_dataset_dir(tmp_path: Path) -> None:
    _expect_error(tmp_path / "nowhere", "not found")


def test_ungeneratable_missing_dataset_says_so(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="cannot make humanoidmaze-large-navigate-v0"):
        dataset.load("humanoidmaze-large-navigate-v0", tmp_path)
    # antmaze is generated, walked by the ant expert: the suggested command passes it.
    fix = "coghp datagen --env antmaze-large-navigate-v0 --out .* --expert experts/ant`"
    with pytest.raises(DatasetError, match=fix):
        dataset.load("antmaze-large-navigate-v0", tmp_path)


def test_truncated_file(nav_dir: Path) -> None:
    path = nav_dir / f"{NAV}.npz"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    _expect_error(nav_dir, str(path), "not a readable npz")


def test_corrupted_member(nav_dir: Path) -> None:
    """Zip directory intact, compressed bytes of the first member (observations) damaged."""
    path = nav_dir / f"{NAV}-val.npz"
    data = bytearray(path.read_bytes())
    for offset in range(200, 1200):
        data[offset] ^= 0xFF
    path.write_bytes(bytes(data))
    _expect_error(nav_dir, str(path), "'observations'", "damaged")


def test_not_a_zip(nav_dir: Path) -> None:
    path = nav_dir / f"{NAV}.npz"
    path.write_text("this is not a dataset\n")
    _expect_error(nav_dir, str(path), "not a readable npz")


def test_single_npy_instead_of_npz(nav_dir: Path) -> None:
    path = nav_dir / f"{NAV}.npz"
    with open(path, "wb") as f:
        np.save(f, np.zeros((3, 2)))
    _expect_error(nav_dir, str(path), "single .npy")


@pytest.mark.parametrize("key", ["observations", "actions", "terminals"])
def test_missing_key(nav_dir: Path, key: str) -> None:
    path = nav_dir / f"{NAV}.npz"
    arrays = _arrays(path)
    del arrays[key]
    np.savez(path, **arrays)
    _expect_error(nav_dir, str(path), f"no key '{key}'")


def _rewrite(path: Path, **changes: np.ndarray) -> None:
    arrays = _arrays(path)
    arrays.update(changes)
    np.savez(path, **arrays)


def test_inconsistent_lengths(nav_dir: Path) -> None:
    path = nav_dir / f"{NAV}.npz"
    actions = _arrays(path)["actions"]
    _rewrite(path, actions=actions[:-5])
    _expect_error(nav_dir, str(path), "inconsistent lengths", "'actions'")


def test_inconsistent_optional_key(nav_dir: Path) -> None:
    path = nav_dir / f"{NAV}-val.npz"
    _rewrite(path, qvel=_arrays(path)["qvel"][:10])
    _expect_error(nav_dir, str(path), "'qvel'")


def test_wrong_ndim(nav_dir: Path) -> None:
    path = nav_dir / f"{NAV}.npz"
    _rewrite(path, observations=_arrays(path)["observations"][:, 0])
    _expect_error(nav_dir, str(path), "'observations'", "1 dimensions")


def test_non_finite(nav_dir: Path) -> None:
    path = nav_dir / f"{NAV}.npz"
    actions = _arrays(path)["actions"]
    actions[17, 1] = np.nan
    actions[18, 0] = np.inf
    _rewrite(path, actions=actions)
    _expect_error(nav_dir, str(path), "'actions'", "2 non-finite")


@pytest.mark.parametrize("split, key, value, fragment", [
    ("", "observations", 1e30, "[-1e+06, 1e+06]"),  # one finite 1e30 would drive every loss to inf
    ("-val", "actions", 3.0, "[-1, 1]"),  # the env's action bounds
])
def test_finite_values_far_outside_the_env_are_caught(nav_dir: Path, split: str, key: str, value: float,
                                                      fragment: str) -> None:
    path = nav_dir / f"{NAV}{split}.npz"
    array = _arrays(path)[key]
    array[123, 1] = value
    _rewrite(path, **{key: array})
    _expect_error(nav_dir, str(path), f"{key!r} holds {value:.6g} at step 123, far outside", fragment)


def test_actions_of_another_size_than_the_envs_are_caught(nav_dir: Path) -> None:
    """A pointmaze dataset with 3-D actions would train an agent whose policy cannot drive the 2-D env."""
    path = nav_dir / f"{NAV}.npz"
    actions = _arrays(path)["actions"]
    _rewrite(path, actions=np.concatenate([actions, actions[:, :1]], axis=1))
    _expect_error(nav_dir, str(path), "actions of shape (3,)", "(2,)", "another environment")


def test_no_terminal(nav_dir: Path) -> None:
    path = nav_dir / f"{NAV}.npz"
    _rewrite(path, terminals=np.zeros(6 * 1001, dtype=bool))
    _expect_error(nav_dir, str(path), "'terminals'", "no episode end")


def test_last_step_not_terminal(nav_dir: Path) -> None:
    path = nav_dir / f"{NAV}.npz"
    arrays = _arrays(path)
    _rewrite(path, **{key: value[:-3] for key, value in arrays.items()})  # file cut mid-episode
    _expect_error(nav_dir, str(path), "'terminals'", "last step")


def test_terminals_not_binary(nav_dir: Path) -> None:
    path = nav_dir / f"{NAV}.npz"
    terminals = _arrays(path)["terminals"].astype(np.float32)
    terminals[5] = 0.5
    _rewrite(path, terminals=terminals)
    _expect_error(nav_dir, str(path), "'terminals'", "other than 0 and 1")


def test_object_array_rejected(nav_dir: Path) -> None:
    path = nav_dir / f"{NAV}.npz"
    arrays = _arrays(path)
    arrays["actions"] = np.array([object()] * len(arrays["actions"]), dtype=object)
    np.savez(path, **arrays)
    _expect_error(nav_dir, str(path), "'actions'")


def test_float_terminals_accepted(nav_dir: Path) -> None:
    """OGBench's own files may store terminals as float32."""
    path = nav_dir / f"{NAV}.npz"
    _rewrite(path, terminals=_arrays(path)["terminals"].astype(np.float32))
    env, train, _ = dataset.load(NAV, nav_dir)
    assert train["terminals"].sum() == 6
    env.close()
