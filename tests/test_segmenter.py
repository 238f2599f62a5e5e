from dataclasses import replace
from pathlib import Path

import mlflow
import numpy as np
import pytest
import torch
from torchvision.models import vgg11

from maskgd.augment import AppearanceConfig
from maskgd.masks import central_object_mask, whiten
from maskgd.models.segmenter import Segmenter, SegmenterConfig
from maskgd.models.weights import WeightsError
from maskgd.segment import height_channel, predict_masks, segmenter_input, table_channel
from maskgd.tracking import SEGMENTER, register_pytorch_model, use_store
from maskgd.training.run import START, TrainerConfig, fit, make_logger
from maskgd.training.segmentation import MaskDataset, SegmentationDataModule, SegmenterLitModule

TINY = {"encoder": "vgg11", "width": 0.125, "decoder_channels": [8, 8, 16, 16]}


@pytest.mark.parametrize("size", [(64, 64), (97, 131), (480, 640)])
@pytest.mark.parametrize("input_size", [None, 48])
def test_forward_keeps_the_input_size(size, input_size):
    model = Segmenter(SegmenterConfig(**TINY, input_size=input_size)).eval()
    with torch.no_grad():
        assert model(torch.rand(2, 3, *size)).shape == (2, 1, *size)


def test_paper_encoder_is_vgg16_with_four_downsamplings():
    model = Segmenter(SegmenterConfig(encoder="vgg16", width=1.0, decoder_channels=(32, 64, 128, 256)))
    assert model.encoder.channels == [64, 128, 256, 512, 512]
    features = model.encoder(torch.rand(1, 3, 64, 64))
    assert [f.shape[-1] for f in features] == [64, 32, 16, 8, 4]


def test_deep_supervision_has_a_head_per_top_node():
    model = Segmenter(SegmenterConfig(**TINY, deep_supervision=True))
    assert [o.shape for o in model.forward_all(torch.rand(1, 3, 64, 64))] == [(1, 1, 64, 64)] * 4


def test_encoder_weights_from_a_local_file(tmp_path):
    reference = {k: v for k, v in vgg11().state_dict().items() if k.startswith("features.")}
    torch.save(reference, tmp_path / "vgg11.pth")
    model = Segmenter(
        SegmenterConfig(
            encoder="vgg11", width=1.0, decoder_channels=(8, 8, 16, 16), pretrained=str(tmp_path / "vgg11.pth")
        )
    )
    torch.testing.assert_close(model.encoder.features[0].weight, reference["features.0.weight"])
    with pytest.raises(WeightsError, match="no such weights file"):
        Segmenter(SegmenterConfig(encoder="vgg11", pretrained=str(tmp_path / "missing.pth")))
    torch.save({"features.0.weight": torch.zeros(1)}, tmp_path / "wrong.pth")
    with pytest.raises(WeightsError, match="wrong.pth: weights do not fit"):
        Segmenter(SegmenterConfig(encoder="vgg11", pretrained=str(tmp_path / "wrong.pth")))
    with pytest.raises(ValueError, match="width 1.0"):
        SegmenterConfig(encoder="vgg11", width=0.5, pretrained="imagenet")


def test_the_height_channel_is_relative_to_the_table_whatever_the_camera_distance():
    rows, cols = np.mgrid[0:120, 0:160]
    table = 0.7 + 0.0003 * rows + 0.0001 * cols  # a tilted table, 70 cm away
    depth = table.copy()
    depth[40:70, 60:100] -= 0.05  # an object 5 cm tall
    depth[100:, :30] += 0.3  # the floor beyond the board's edge
    height = height_channel(depth)
    assert height.dtype == np.float32 and height.shape == depth.shape
    np.testing.assert_allclose(height[40:70, 60:100], 0.5, atol=1e-3)
    assert np.abs(height[:30, 110:]).max() < 1e-3 and (height[100:, :30] == -1).all()
    np.testing.assert_allclose(height_channel(depth + 0.6), height, atol=1e-3)  # a camera 60 cm higher


def test_a_height_reading_segmenter_takes_four_channels_and_imagenet_weights_for_three(tmp_path):
    model = Segmenter(SegmenterConfig(**TINY, inputs="rgbh")).eval()
    with torch.no_grad():
        assert model(torch.rand(2, 4, 64, 64)).shape == (2, 1, 64, 64)
    reference = {k: v for k, v in vgg11().state_dict().items() if k.startswith("features.")}
    torch.save(reference, tmp_path / "vgg11.pth")
    config = SegmenterConfig(
        encoder="vgg11", width=1.0, decoder_channels=(8, 8, 16, 16), pretrained=str(tmp_path / "vgg11.pth")
    )
    first = Segmenter(replace(config, inputs="rgbh")).encoder.features[0].weight
    torch.testing.assert_close(first[:, :3], reference["features.0.weight"])
    assert (first[:, 3] == 0).all()
    with pytest.raises(ValueError, match="inputs must be one of"):
        SegmenterConfig(inputs="depth")
    image = np.zeros((32, 32, 3), np.uint8)
    assert segmenter_input(model, image, np.full((32, 32), 0.7, np.float32)).shape == (4, 32, 32)
    with pytest.raises(ValueError, match="needs the depth image"):
        segmenter_input(model, image, None)


def test_the_table_channel_is_the_colours_distance_from_the_views_own_table():
    """Whatever the table's colour, its band reads near 0 and an object of another colour 1; a
    grey table and a green one give the same channel for the same object."""
    channels = []
    for table in ((200, 200, 200), (40, 140, 60)):
        image = np.zeros((160, 160, 3), np.uint8)
        image[:] = table
        image = np.clip(image + np.random.default_rng(0).normal(0, 3, image.shape), 0, 255).astype(np.uint8)
        image[60:100, 50:110] = (200, 30, 30)
        channel = table_channel(image)
        assert channel.dtype == np.float32 and channel.shape == (160, 160)
        assert channel[:16].mean() < 0.1 and channel[60:100, 50:110].min() == 1.0
        channels.append(channel)
    assert np.abs(channels[0][60:100, 50:110] - channels[1][60:100, 50:110]).max() == 0.0


def test_a_segmenter_reading_the_table_channel_takes_five_channels(prepared_root):
    model = Segmenter(SegmenterConfig(**TINY, inputs="rgbht")).eval()
    with torch.no_grad():
        assert model(torch.rand(2, 5, 64, 64)).shape == (2, 1, 64, 64)
    image = np.random.default_rng(0).integers(0, 255, (32, 32, 3), dtype=np.uint8)
    depth = np.full((32, 32), 0.7, np.float32)
    channels = segmenter_input(model, image, depth)
    assert channels.shape == (5, 32, 32)
    np.testing.assert_array_equal(channels[4].numpy(), table_channel(image))
    with pytest.raises(ValueError, match="needs the depth image"):
        segmenter_input(model, image, None)
    dataset, plain = (
        MaskDataset(prepared_root / "train", inputs="rgbht"),
        MaskDataset(prepared_root / "train", inputs="rgbh"),
    )
    (five, mask), (four, same_mask) = dataset[0], plain[0]
    assert five.shape[0] == 5 and torch.equal(five[:4], four) and torch.equal(mask, same_mask)
    assert all(m.shape == (32, 32) for m in predict_masks(model, [image] * 3, [depth] * 3))


def test_colour_only_masks_come_from_a_colour_reading_segmenter_or_else_from_grabcut():
    torch.manual_seed(0)
    images = [np.random.default_rng(i).integers(0, 255, (32, 32, 3), dtype=np.uint8) for i in range(2)]
    depths = [np.full((32, 32), 0.7, np.float32)] * 2
    height_reading = Segmenter(SegmenterConfig(**TINY, inputs="rgbh")).eval()
    for got, image in zip(predict_masks(height_reading, images, depths, colour_only=True), images, strict=True):
        np.testing.assert_array_equal(got, central_object_mask(image))  # the depth is not read
    colours = Segmenter(SegmenterConfig(**TINY)).eval()
    for got, own in zip(predict_masks(colours, images, colour_only=True), predict_masks(colours, images), strict=True):
        np.testing.assert_array_equal(got, own)


def test_a_segmenter_trained_on_blank_heights_reads_a_view_without_depth_as_one():
    model = Segmenter(SegmenterConfig(**TINY, inputs="rgbh", height_dropout=0.3)).eval()
    image = np.full((32, 32, 3), 90, np.uint8)
    blank = segmenter_input(model, image, None)
    assert blank.shape == (4, 32, 32) and (blank[3] == 0).all()
    torch.testing.assert_close(blank[:3], segmenter_input(model, image, np.full((32, 32), 0.7, np.float32))[:3])
    for wrong in ({"height_dropout": 0.3}, {"inputs": "rgbh", "height_dropout": 1.5}):
        with pytest.raises(ValueError, match="height_dropout is a share"):
            SegmenterConfig(**wrong)


def test_height_dropout_blanks_a_share_of_views_anew_each_epoch_and_nothing_else(prepared_root):
    plain = MaskDataset(prepared_root / "train", inputs="rgbh")
    dropped = MaskDataset(prepared_root / "train", seed=3, inputs="rgbh", height_dropout=0.5)
    assert not plain.height_dropout and not any(plain[i][0][3].eq(0).all() for i in range(len(plain)))

    def blanked(epoch: int) -> list[int]:
        dropped.appearance.epoch = epoch
        views = [dropped[i] for i in range(len(dropped))]
        for (image, mask), (colours, true_mask) in zip(views, (plain[i] for i in range(len(plain))), strict=True):
            assert torch.equal(image[:3], colours[:3]) and torch.equal(mask, true_mask)
        return [i for i, (image, _) in enumerate(views) if image[3].eq(0).all()]

    first = blanked(0)
    assert 0 < len(first) < len(dropped) and blanked(0) == first  # seeded: the same epoch, the same views
    assert any(blanked(epoch) != first for epoch in (1, 2, 3))
    with pytest.raises(ValueError, match="height_dropout is a share"):
        MaskDataset(prepared_root / "train", inputs="rgbh", height_dropout=-0.1)


def test_appearance_changes_are_seeded_per_view_and_epoch_and_leave_masks_and_height(prepared_root):
    appearance = AppearanceConfig(hue=40, saturation=0.3, brightness=0.3, contrast=0.3, gamma=0.3, noise=0.5)
    plain = MaskDataset(prepared_root / "train", inputs="rgbh")
    changed = MaskDataset(prepared_root / "train", appearance, seed=3, inputs="rgbh")
    again = MaskDataset(prepared_root / "train", appearance, seed=3, inputs="rgbh")
    image, mask = changed[1]
    assert image.shape[0] == 4 and not torch.equal(image[:3], plain[1][0][:3])
    torch.testing.assert_close(image[3], plain[1][0][3])  # the height channel is not an appearance
    assert torch.equal(mask, plain[1][1])
    assert torch.equal(again[1][0], image)  # the same view, epoch and seed: the same change
    changed.appearance.epoch = 1
    assert not torch.equal(changed[1][0], image)


def test_whitening_paints_only_the_background():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (40, 50, 3), dtype=np.uint8)
    mask = np.zeros((40, 50), bool)
    mask[10:30, 5:25] = True
    white = whiten(image, mask)
    assert (white[~mask] == 255).all()
    np.testing.assert_array_equal(white[mask], image[mask])


def test_training_logs_resumes_and_registers(prepared_root, mlflow_root, tmp_path):
    settings = {"model": TINY, "seed": 0}
    checkpoints = tmp_path / "checkpoints"

    def train(epochs: int):
        torch.manual_seed(0)
        return fit(
            SegmenterLitModule(model=TINY, lr=3e-3),
            SegmentationDataModule(prepared_root, batch_size=6),
            checkpoints,
            settings,
            TrainerConfig(),
            max_epochs=epochs,
            monitor="val/iou",
            make_logger=lambda run_id: make_logger(mlflow_root, SEGMENTER, "test", {"git_commit": "x"}, run_id),
        )

    first = train(1)
    assert not first.resumed and (checkpoints / "last.ckpt").exists() and first.best_checkpoint.exists()
    second = train(2)  # the same settings: picks up after epoch 1, in the same MLflow run
    assert second.resumed and second.run_id == first.run_id and second.epochs == 2

    client = use_store(mlflow_root)
    run = client.get_run(first.run_id)
    assert {"train/loss_epoch", "val/iou", "val/dice"} <= set(run.data.metrics)
    assert len(client.get_metric_history(first.run_id, "val/iou")) == 2
    assert run.data.tags["git_commit"] == "x"
    assert any(a.path == "overlays" for a in client.list_artifacts(first.run_id))

    best = SegmenterLitModule.load_from_checkpoint(second.best_checkpoint, map_location="cpu").model.eval()
    version = register_pytorch_model(mlflow_root, second.run_id, best, SEGMENTER)
    loaded = mlflow.pytorch.load_model(f"models:/{SEGMENTER}/{version.version}")
    val = MaskDataset(prepared_root / "val")
    images = [(val.images[i].permute(1, 2, 0).numpy()) for i in range(len(val))]
    for ours, theirs in zip(predict_masks(best, images), predict_masks(loaded, images), strict=True):
        np.testing.assert_array_equal(ours, theirs)


def test_the_last_checkpoint_is_the_last_epoch_whichever_was_best(prepared_root, tmp_path):
    torch.manual_seed(0)
    result = fit(  # the lowest IoU is the best here: an early epoch, not the last
        SegmenterLitModule(model=TINY, lr=3e-3),
        SegmentationDataModule(prepared_root, batch_size=6),
        tmp_path,
        {},
        TrainerConfig(),
        max_epochs=3,
        monitor="val/iou",
        mode="min",
    )
    last = torch.load(tmp_path / "last.ckpt", map_location="cpu", weights_only=False)
    best = torch.load(result.best_checkpoint, map_location="cpu", weights_only=False)
    assert last["epoch"] == 2 and best["epoch"] < 2
    assert last["global_step"] > best["global_step"]


def test_a_training_that_keeps_its_last_epoch_leaves_it_as_best_unless_the_parent_stays(prepared_root, tmp_path):
    def train(folder: str, start_competes: bool, mode: str = "max"):
        torch.manual_seed(0)
        return fit(
            SegmenterLitModule(model=TINY, lr=3e-3),
            SegmentationDataModule(prepared_root, batch_size=6),
            tmp_path / folder,
            {},
            TrainerConfig(),
            max_epochs=3,
            monitor="val/iou",
            mode=mode,
            start_competes=start_competes,
            keep="last",
        )

    def weights(path: Path) -> dict:
        return torch.load(path, map_location="cpu", weights_only=False)["state_dict"]

    kept = train("scratch", start_competes=False, mode="min")  # the best by its monitor is an early epoch
    assert torch.load(kept.best_checkpoint, weights_only=False)["epoch"] == 2 and not kept.kept_start
    for name, tensor in weights(tmp_path / "scratch/last.ckpt").items():
        torch.testing.assert_close(weights(kept.best_checkpoint)[name], tensor, rtol=0, atol=0)
    # A fine-tuning whose last epoch does not beat where it started keeps the start, as with keep="best".
    stays = train("parent", start_competes=True, mode="min")
    assert stays.kept_start and not (tmp_path / "parent" / START).exists()
    with pytest.raises(ValueError, match="keep"):
        fit(None, None, tmp_path / "x", {}, TrainerConfig(), 1, "val/iou", keep="first")


def test_half_written_checkpoint_is_set_aside(prepared_root, tmp_path):
    checkpoints = tmp_path / "checkpoints"
    kwargs = dict(settings={"model": TINY}, trainer_config=TrainerConfig(), monitor="val/iou")
    fit(
        SegmenterLitModule(model=TINY),
        SegmentationDataModule(prepared_root, batch_size=6),
        checkpoints,
        max_epochs=1,
        **kwargs,
    )
    last = checkpoints / "last.ckpt"
    last.write_bytes(last.read_bytes()[:1000])
    result = fit(
        SegmenterLitModule(model=TINY),
        SegmentationDataModule(prepared_root, batch_size=6),
        checkpoints,
        max_epochs=1,
        **kwargs,
    )
    assert not result.resumed and (checkpoints / "last.ckpt.corrupt").exists() and last.exists()


def test_changed_settings_start_afresh(prepared_root, tmp_path):
    checkpoints = tmp_path / "checkpoints"
    common = dict(trainer_config=TrainerConfig(), monitor="val/iou", max_epochs=1)
    fit(
        SegmenterLitModule(model=TINY),
        SegmentationDataModule(prepared_root, batch_size=6),
        checkpoints,
        settings={"lr": 1},
        **common,
    )
    result = fit(
        SegmenterLitModule(model=TINY),
        SegmentationDataModule(prepared_root, batch_size=6),
        checkpoints,
        settings={"lr": 2},
        **common,
    )
    assert not result.resumed
