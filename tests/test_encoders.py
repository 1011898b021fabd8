"""Encoder pretraining on real collected datasets: train, save, reload frozen, resume, probe."""

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from maniskill_tactile.encoders import PretrainConfig, load_encoder, run_pretrain
from maniskill_tactile.encoders.pretrain import PRESETS
from maniskill_tactile.encoders.augment import Augmentation
from maniskill_tactile.encoders.checkpoint import save_encoder
from maniskill_tactile.encoders.data import contact_state, load_frames, object_pose, relative_pose
from maniskill_tactile.encoders.networks import ImageEncoder
from maniskill_tactile.objects.splits import load_split
from maniskill_tactile.presets import with_preset
from maniskill_tactile.run_folder import build_config

MSTACTILE = str(Path(sys.executable).with_name("mstactile"))
ENV = {**os.environ, "HF_HUB_OFFLINE": "1"}
TINY_OBJECTS = ["box:0.04x0.04x0.05", "cylinder:0.022x0.09"]
HELD_OUT_OBJECT = "box:0.03x0.06x0.04"


def collect(out: Path, objects: list[str], episodes: int, steps: int, seed: int = 0) -> Path:
    result = subprocess.run([MSTACTILE, "collect", "--objects", *objects, "--episodes", str(episodes),
                             "--episode-steps", str(steps), "--seed", str(seed), "--workers", "2", "--out", str(out)],
                            capture_output=True, text=True, timeout=900, env=ENV)
    assert result.returncode == 0, result.stderr[-2000:]
    return out


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    return collect(tmp_path_factory.mktemp("tiny") / "ds", TINY_OBJECTS, episodes=4, steps=40)


@pytest.fixture(scope="module")
def heldout(tmp_path_factory) -> Path:
    """Episodes of an object that `tiny` lacks."""
    return collect(tmp_path_factory.mktemp("heldout") / "ds", [HELD_OUT_OBJECT], episodes=2, steps=40, seed=100)


def tiny_config(data: Path, out: Path, **changes) -> PretrainConfig:
    options = dict(data=(data,), out=out, steps=4, batch_size=16, save_every=2, eval_every=2,
                   validation_fraction=0.25, reconstruction_weight=1.0, contrastive_weight=1.0, state_weight=1.0,
                   contact_weight=1.0, device="cpu")  # every objective, so each is exercised
    return build_config(PretrainConfig, **{**options, **changes})


def test_pretrain_save_reload_frozen(tiny, heldout, tmp_path):
    assert run_pretrain(tiny_config(tiny, tmp_path / "ck", heldout_data=(heldout,))) == 0
    for name in ("encoder.pt", "train_state.pt", "config.json", "metrics.json", "report.md", "reconstructions.png"):
        assert (tmp_path / "ck" / name).is_file(), name
    datasets = json.loads((tmp_path / "ck" / "datasets.json").read_text())
    assert datasets["train"][0]["episodes"] == 4 and datasets["train"][0]["wrist_size"] == 64
    assert datasets["train"][0]["collection"] == json.loads((tiny / "meta" / "mstactile_collection.json").read_text())
    metrics = json.loads((tmp_path / "ck" / "metrics.json").read_text())
    assert set(metrics["validation_losses"]) == {"reconstruction", "state", "contrastive", "contact"}
    assert set(metrics["probes"]["pretrained"]) == {"validation", "heldout"}
    assert "| pretrained |" in (tmp_path / "ck" / "report.md").read_text()
    # what the weights depend on beside the seed and data, as this process ran it
    assert metrics["computed_on"] == dict(device="cpu", torch_threads=torch.get_num_threads(),
                                          cpu_capability=torch.backends.cpu.get_cpu_capability(),
                                          torch=torch.__version__)
    assert f"with\n{torch.get_num_threads()} torch thread(s)" in (tmp_path / "ck" / "report.md").read_text()

    encoder = load_encoder(tmp_path / "ck")
    assert encoder.image_size == 64 and encoder.embedding_dim == 64
    assert not any(p.requires_grad for p in encoder.parameters())
    encoder.train()
    assert not any(module.training for module in encoder.modules())
    frames, _ = load_frames([tiny])
    images = frames.images[:5].numpy()
    first, second = encoder.embed(images), encoder.embed(torch.from_numpy(images))
    assert first.shape == (5, 64) and first.dtype == torch.float32 and not first.requires_grad
    assert torch.equal(first, second)
    one_at_a_time = torch.cat([encoder.embed(images[i:i + 1]) for i in range(5)])
    torch.testing.assert_close(one_at_a_time, first, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="32x32 px given to an encoder trained on 64x64 px"):
        encoder.embed(np.zeros((1, 32, 32, 3), np.uint8))


def test_resume_continues_the_same_run(tiny, tmp_path):
    run_pretrain(tiny_config(tiny, tmp_path / "straight", steps=4))
    run_pretrain(tiny_config(tiny, tmp_path / "resumed", steps=2))
    run_pretrain(tiny_config(tiny, tmp_path / "resumed", steps=4, resume=True))
    straight, resumed = (torch.load(tmp_path / name / "encoder.pt")["state_dict"] for name in ("straight", "resumed"))
    for key in straight:
        assert torch.equal(straight[key], resumed[key]), key
    with pytest.raises(ValueError, match="other options \\(first difference: 'seed', 0 there, 1 asked\\)"):
        run_pretrain(tiny_config(tiny, tmp_path / "resumed", steps=6, seed=1, resume=True))


@pytest.mark.parametrize("changes,message", [
    (dict(state_weight=0.0, contact_weight=0.0, reconstruction_weight=0.0, contrastive_weight=0.0),
     "every objective weight is 0"),
    (dict(architecture="vit"), "--architecture='vit' is not allowed"),
    (dict(steps=0), "--steps=0 is not allowed"),
])
def test_bad_options_raise_one_line(tiny, tmp_path, changes, message):
    with pytest.raises(ValueError, match=message) as error:
        run_pretrain(tiny_config(tiny, tmp_path / "ck", **changes))
    assert "\n" not in str(error.value)


def test_heldout_data_must_be_new_to_the_encoder(tiny, heldout, tmp_path, monkeypatch):
    monkeypatch.chdir(tiny.parent)
    for same in (tiny, Path(tiny.name), tiny / "meta" / ".."):
        with pytest.raises(ValueError, match=re.escape(f"--heldout-data '{same}' is also in --data; held-out")):
            run_pretrain(tiny_config(tiny, tmp_path / "ck", heldout_data=(heldout, same)))
    split_object = load_split("train10").objects[0]
    cases = [  # (training data, held-out data, the objects named)
        (tiny, with_collection_env(tiny, tmp_path / "copy"), sorted(TINY_OBJECTS)),
        (tiny, with_collection_env(heldout, tmp_path / "mixed", objects=[HELD_OUT_OBJECT, TINY_OBJECTS[1]]),
         [TINY_OBJECTS[1]]),
        (with_collection_env(tiny, tmp_path / "split", objects=["train10"]),  # a split name is expanded
         with_collection_env(heldout, tmp_path / "one", objects=[split_object]), [split_object]),
    ]
    for data, held_out, shared in cases:
        with pytest.raises(ValueError, match=re.escape(f"--heldout-data shares {len(shared)} object(s) with --data: "
                                                       f"{', '.join(shared)}; ")) as error:
            run_pretrain(tiny_config(data, tmp_path / "ck", heldout_data=(held_out,)))
        assert "\n" not in str(error.value)
    assert not (tmp_path / "ck").exists()


def test_bad_folders_raise_one_line(tiny, tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="is not a LeRobot dataset"):
        run_pretrain(tiny_config(tmp_path / "empty", tmp_path / "ck"))
    with pytest.raises(ValueError, match="is not an encoder checkpoint"):
        load_encoder(tmp_path / "empty")
    with pytest.raises(ValueError, match="no dataset given"):
        load_frames([])


@pytest.mark.parametrize("content", [b"", b"junk", b"PK\x03\x04truncated"])
def test_a_file_torch_cannot_read_is_one_line_for_encoders_and_resnet_weights(tmp_path, content):
    (tmp_path / "ck").mkdir()
    (tmp_path / "ck" / "encoder.pt").write_bytes(content)
    with pytest.raises(ValueError, match="the encoder checkpoint .*encoder.pt' is not a readable torch file") as info:
        load_encoder(tmp_path / "ck")
    assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match="--resnet-weights .*encoder.pt' is not a readable torch file") as info:
        ImageEncoder("resnet18", 64, 16, [0.5] * 3, [0.2] * 3, tmp_path / "ck" / "encoder.pt")
    assert "\n" not in str(info.value)


def test_a_torch_file_that_is_no_encoder_is_one_line(tmp_path):
    (tmp_path / "ck").mkdir()
    torch.save([1, 2], tmp_path / "ck" / "encoder.pt")
    with pytest.raises(ValueError, match="is not an encoder of `mstactile pretrain`"):
        load_encoder(tmp_path / "ck")
    with pytest.raises(ValueError, match="holds a list, not a state dict"):
        ImageEncoder("resnet18", 64, 16, [0.5] * 3, [0.2] * 3, tmp_path / "ck" / "encoder.pt")


def test_preset_fills_the_options_left_at_their_defaults(tmp_path):
    preset = tmp_path / "p.json"
    preset.write_text(json.dumps(dict(data=["a", "b"], steps=7, state_weight=0.5)))
    cfg = with_preset(build_config(PretrainConfig, preset=preset, steps=9))
    assert cfg.data == (Path("a"), Path("b")) and cfg.run.steps == 9 and cfg.state_weight == 0.5
    preset.write_text(json.dumps(dict(stepz=7)))
    with pytest.raises(ValueError, match="has option 'stepz'"):
        with_preset(build_config(PretrainConfig, preset=preset))
    for name in ("default.json",):  # the shipped presets name only real options
        with_preset(build_config(PretrainConfig, preset=PRESETS / name))


def lerobot_dataset(root: Path, features: dict, frames: list[dict]) -> Path:
    """A small LeRobot dataset written through LeRobot's own API (PNG images, no env)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    dataset = LeRobotDataset.create("test/ds", fps=20, root=root, features=features, use_videos=False)
    for frame in frames:
        dataset.add_frame({**frame, "task": "t"})
    dataset.save_episode()
    dataset.finalize()
    return root


def test_datasets_without_wrist_images_or_of_mixed_sizes_are_refused(tiny, tmp_path):
    state = dict(dtype="float32", shape=(2,), names=["a", "b"])
    no_images = lerobot_dataset(tmp_path / "no_images", {"observation.state": state},
                                [{"observation.state": np.zeros(2, np.float32)}] * 2)
    with pytest.raises(ValueError, match="has no wrist images"):
        load_frames([no_images])
    wrist = dict(dtype="image", shape=(32, 32, 3), names=["height", "width", "channels"])
    small = lerobot_dataset(tmp_path / "small", {"observation.images.wrist": wrist},
                            [{"observation.images.wrist": np.zeros((32, 32, 3), np.uint8)}] * 2)
    with pytest.raises(ValueError, match="datasets of different wrist sizes mixed"):
        load_frames([tiny, small])


def with_collection_env(source: Path, root: Path, **env) -> Path:
    """A copy of dataset `source` whose collection record's env options are changed (None: removed)."""
    shutil.copytree(source, root)
    record_file = root / "meta" / "mstactile_collection.json"
    record = json.loads(record_file.read_text())
    record["env"] = {k: v for k, v in {**record["env"], **env}.items() if v is not None}
    record_file.write_text(json.dumps(record))
    return root


def test_the_wrist_camera_fov_travels_from_the_dataset_to_the_encoder(tiny, tmp_path):
    narrow = with_collection_env(tiny, tmp_path / "narrow", wrist_camera_fov=50.0)
    unrecorded = with_collection_env(tiny, tmp_path / "unrecorded", wrist_camera_fov=None)
    assert load_frames([tiny])[0].camera_fov == 90.0 and load_frames([unrecorded])[0].camera_fov == 90.0
    with pytest.raises(ValueError, match=r"datasets of different wrist camera fields of view \(degrees\) mixed"):
        load_frames([tiny, narrow])
    with pytest.raises(ValueError, match="--heldout-data wrist camera field of view is 90.0 degrees, --data's 50.0"):
        run_pretrain(tiny_config(narrow, tmp_path / "refused", heldout_data=(tiny,)))
    assert not (tmp_path / "refused").exists()
    assert run_pretrain(tiny_config(narrow, tmp_path / "ck", heldout_data=(), architecture="keypoints")) == 0
    encoder = load_encoder(tmp_path / "ck")
    assert encoder.camera_fov == 50.0 and encoder.embed(load_frames([narrow])[0].images[:3]).shape == (3, 64)


def test_a_conv_encoder_saved_before_the_fov_option_still_loads(tmp_path):
    """Its parameter names are the checkpoints' (no renamed layer), and a spec without the field of
    view is ManiSkill's 90 degree hand camera, the only one before the option."""
    torch.manual_seed(0)
    encoder = ImageEncoder("conv", 64, 8)
    assert [k for k in encoder.state_dict() if k.startswith("network.convs")] == [
        f"network.convs.{i}.{p}" for i in (0, 2, 4, 6) for p in ("weight", "bias")]
    save_encoder(encoder, tmp_path)
    saved = torch.load(tmp_path / "encoder.pt", weights_only=True)
    del saved["spec"]["camera_fov"]
    torch.save(saved, tmp_path / "encoder.pt")
    loaded = load_encoder(tmp_path)
    assert loaded.camera_fov == 90.0
    images = torch.randint(0, 256, (2, 64, 64, 3), dtype=torch.uint8)
    assert torch.equal(loaded.embed(images), encoder.eval()(images.permute(0, 3, 1, 2).float()))


def test_object_pose_in_the_tcp_frame_by_column_name():
    # TCP at (1, 0, 0) turned 90 degrees about z: its x axis is world +y
    half = np.sqrt(0.5)
    tcp = np.array([[1, 0, 0, half, 0, 0, half]], np.float32)
    obj = np.array([[1, 2, 0.5, 1, 0, 0, 0]], np.float32)
    position, rotation = relative_pose(tcp, obj)
    np.testing.assert_allclose(position, [[2, 0, 0.5]], atol=1e-6)  # world +y is the TCP's +x
    np.testing.assert_allclose(rotation, [[0, -1, 0, 1, 0, 0]], atol=1e-6)  # columns of R_z(-90)
    names = [f"noisy_object_{c}" for c in ("x", "y", "z", "qw", "qx", "qy", "qz")] + \
            [f"object_{c}" for c in ("x", "y", "z", "qw", "qx", "qy", "qz")]
    table = {"observation.environment_state": np.arange(14, dtype=np.float32)[None]}
    features = {"observation.environment_state": dict(names=names)}
    np.testing.assert_array_equal(object_pose(table, features), [np.arange(7, 14)])  # found by name
    table["privileged.object_pose"] = np.full((1, 7), 5.0, np.float32)
    features["privileged.object_pose"] = dict(names=None)
    np.testing.assert_array_equal(object_pose(table, features), np.full((1, 7), 5.0))  # the new schema wins


def test_position_probe_leaves_out_objects_out_of_range():
    from maniskill_tactile.encoders.data import Frames
    from maniskill_tactile.encoders.probes import probe_scores

    rng = np.random.default_rng(0)
    position = rng.uniform(-0.2, 0.2, (400, 3)).astype(np.float32)
    position[::50] = [0, 0, -2.0]  # dropped objects on the floor, 2 m away
    features = position + rng.normal(0, 0.01, position.shape)  # features that see the object when in range
    features[::50] = 0
    frames = Frames(torch.zeros(400, 1, 1, 3, dtype=torch.uint8), np.arange(400) // 40, position,
                    np.zeros((400, 6), np.float32), np.zeros((400, 2), np.float32))
    assert frames.in_range.sum() == 392
    scores = probe_scores(features[:200], frames.select(np.arange(400) < 200),
                          dict(test=(features[200:], frames.select(np.arange(400) >= 200))))["test"]
    assert scores["position_r2"] > 0.95 and scores["position_error_mm"] < 30


def test_contact_is_the_pad_force_norm_per_finger():
    field = np.zeros((3, 2, 50, 3), np.float32)
    field[1, 0, :, 2] = 0.002  # left pad: 50 taxels x 2 mN = 0.1 N > 0.05 N
    field[2, 1, 0, 0] = 0.04   # right pad: 0.04 N, below the threshold
    np.testing.assert_array_equal(contact_state(field.reshape(3, -1)), [[0, 0], [1, 0], [0, 0]])


def test_augmentation_is_seeded_and_keeps_the_images_in_range():
    images = torch.randint(0, 256, (8, 3, 64, 64)).float()
    augment = Augmentation()
    a = augment(images, torch.Generator().manual_seed(0))
    b = augment(images, torch.Generator().manual_seed(0))
    c = augment(images, torch.Generator().manual_seed(1))
    assert a.shape == images.shape and torch.equal(a, b) and not torch.equal(a, c)
    assert a.min() >= 0 and a.max() <= 255
    shifted = Augmentation(jitter=False)(images, torch.Generator().manual_seed(0))
    # a shift moves the content by at most 4 px: the centre of the image survives somewhere near
    assert any(torch.equal(shifted[0, :, 28:36, 28:36], images[0, :, 28 + dy:36 + dy, 28 + dx:36 + dx])
               for dy in range(-4, 5) for dx in range(-4, 5))


@pytest.mark.slow
def test_pretrained_position_probe_beats_random_init_on_heldout_episodes(tmp_path):
    """A few thousand frames of train10 objects, a few hundred steps of the default objectives."""
    data = collect(tmp_path / "train", ["train10"], episodes=30, steps=100)
    cfg = build_config(PretrainConfig, data=(data,), out=tmp_path / "ck", steps=300, batch_size=64,
                       validation_fraction=0.2, eval_every=100, save_every=300, device="cpu")
    assert run_pretrain(cfg) == 0
    probes = json.loads((tmp_path / "ck" / "metrics.json").read_text())["probes"]
    pretrained, random_init = probes["pretrained"]["validation"], probes["random_init"]["validation"]
    # the issue's bar: it beats random init. Not by R^2: it is against the 6 validation episodes'
    # own mean, below 0 for every feature set here, and its order flips between runs of this
    # test; the error in mm and the contact accuracy rank them robustly.
    assert pretrained["position_error_mm"] < random_init["position_error_mm"] - 10.0
    assert pretrained["contact_accuracy"] > random_init["contact_accuracy"] + 0.1
