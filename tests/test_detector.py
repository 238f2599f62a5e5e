from pathlib import Path

import lightning as L
import mlflow
import numpy as np
import pytest
import torch
from torch import nn
from torchvision.models import resnet

from maskgd.augment import AppearanceConfig
from maskgd.data.images import read_mask, read_rgb
from maskgd.grasp import Grasp, angle_difference, as_array, to_detection_targets
from maskgd.models.detector import RESNETS, DetectorConfig, ScaledResNet, build_detector, decode_detections
from maskgd.models.segmenter import Segmenter, SegmenterConfig
from maskgd.segment import segment_part
from maskgd.tracking import GRASP, register_pytorch_model, use_store
from maskgd.training.grasping import (
    MONITOR,
    GraspDataModule,
    GraspLitModule,
    GraspViews,
    training_epochs,
    validation_figures,
)
from maskgd.training.run import FreezeFirstEpochs, TrainerConfig, fit, make_logger

TINY = {
    "depth": 18,
    "image_size": 64,
    "anchor_sizes": [8, 16, 32],
    "aspect_ratios": [0.25, 0.5, 1.0],
    "rpn_post_nms_top_n_train": 100,
    "rpn_post_nms_top_n_test": 20,
    "sampled_rois": 16,
}


@pytest.mark.parametrize("depth", [18, 34, 50, 101])
def test_every_depth_builds_and_detects(depth):
    model = build_detector(DetectorConfig(depth=depth, image_size=64)).eval()
    assert model.roi_heads.box_predictor.cls_score.out_features == 20  # 19 angle classes + background
    assert model.roi_heads.box_predictor.bbox_pred.out_features == 80  # class-specific boxes
    with torch.no_grad():
        # Heads that keep the anchors' boxes and always say angle class 5: every proposal becomes a
        # detection (random deep features would otherwise throw the boxes out of the image), and each
        # must carry that label.
        predictor = model.roi_heads.box_predictor
        for layer in (model.rpn.head.bbox_pred, predictor.cls_score, predictor.bbox_pred):
            layer.weight.zero_()
            layer.bias.zero_()
        predictor.cls_score.bias[5] = 10.0
        (detection,) = model([torch.rand(3, 64, 64)])
    assert set(detection) == {"boxes", "labels", "scores"}
    assert len(detection["labels"]) > 0 and (detection["labels"] == 5).all()


def test_a_full_width_resnet_is_torchvisions_and_a_narrow_one_scales_every_layer():
    torch.manual_seed(0)
    reference = resnet.resnet50().state_dict()
    torch.manual_seed(0)
    scaled = ScaledResNet(*RESNETS[50][:2], width=1.0).state_dict()
    assert scaled.keys() == reference.keys()
    assert all(torch.equal(scaled[name], reference[name]) for name in reference)
    model = build_detector(DetectorConfig(depth=18, width=0.5, image_size=64)).eval()
    convolutions = [m for m in model.modules() if isinstance(m, torch.nn.Conv2d)]
    assert convolutions[0].out_channels == 32  # the stem's 64, halved
    assert model.backbone.out_channels == 128 and model.roi_heads.box_head.out_channels == 256
    with torch.no_grad():
        (detection,) = model([torch.rand(3, 64, 64)])
    assert set(detection) == {"boxes", "labels", "scores"}
    with pytest.raises(ValueError, match="width must be in"):
        DetectorConfig(width=0.0)
    with pytest.raises(ValueError, match="need width 1.0"):
        DetectorConfig(width=0.5, pretrained="imagenet")


def test_detection_targets_decode_back_to_the_grasps(prepared_root):
    views = GraspViews(prepared_root / "train", None, "labels", bins=19)
    image, target, index = views[0]
    assert image.shape == (3, 64, 64) and 0 <= image.min() and image.max() <= 1
    scores = torch.linspace(1, 0.5, len(target["labels"]))
    decoded = decode_detections({"boxes": target["boxes"], "labels": target["labels"], "scores": scores})
    for scored, truth in zip(decoded, views.grasps[index], strict=True):
        assert (scored.grasp.x, scored.grasp.y) == pytest.approx((truth.x, truth.y), abs=1e-4)
        assert (scored.grasp.w, scored.grasp.h) == pytest.approx((truth.w, truth.h), abs=1e-4)
        assert angle_difference(scored.grasp.theta, truth.theta) <= 90 / 19 + 1e-6
    assert decoded[0].score == pytest.approx(1.0)


def test_only_credible_detections_survive():
    model = build_detector(DetectorConfig(depth=18, image_size=64))
    heads = model.roi_heads
    proposals = [torch.tensor([[10.0, 10, 30, 20], [30, 30, 50, 40]])]
    logits = torch.full((2, 20), -5.0)
    logits[0, 0], logits[0, 3] = 4.0, 2.0  # background beats angle class 3: not credible
    logits[1, 0], logits[1, 7] = 1.0, 3.0  # angle class 7 beats background
    boxes, scores, labels = heads.postprocess_detections(logits, torch.zeros(2, 80), proposals, [(64, 64)])
    assert labels[0].tolist() == [7]
    torch.testing.assert_close(boxes[0][0], proposals[0][1])
    # A box reaching past the image is kept as it is: the un-rotated box of a rotated grasp may.
    wide = [torch.tensor([[-20.0, 10, 90, 20]])]
    boxes, _, _ = heads.postprocess_detections(logits[1:], torch.zeros(1, 80), wide, [(64, 64)])
    torch.testing.assert_close(boxes[0][0], wide[0][0])


def test_a_proposal_sure_of_a_grasp_at_several_angles_is_credible_when_scored_per_proposal():
    proposals = [torch.tensor([[10.0, 10, 30, 20], [30, 30, 50, 40]])]
    probabilities = torch.full((2, 20), 1e-4)
    probabilities[0, 0], probabilities[0, 2:6] = 0.2, 0.2  # the centre of a disc: four angles share 0.8
    probabilities[1, 0], probabilities[1, 9] = 0.45, 0.55  # a chord beside it: one angle, less sure
    logits, regression = probabilities.log(), torch.zeros(2, 80)
    by_class = build_detector(DetectorConfig(depth=18, image_size=64)).roi_heads
    boxes, scores, labels = by_class.postprocess_detections(logits, regression, proposals, [(64, 64)])
    assert labels[0].tolist() == [9]  # under the paper's rule no angle of the centre beats its background
    per_proposal = build_detector(DetectorConfig(depth=18, image_size=64, scoring="proposal")).roi_heads
    boxes, scores, labels = per_proposal.postprocess_detections(logits, regression, proposals, [(64, 64)])
    # One detection per proposal, at its likeliest angle (the first of the tie), the centre's first.
    assert labels[0].tolist() == [2, 9] and scores[0].tolist() == pytest.approx([0.8, 0.55], abs=1e-3)
    torch.testing.assert_close(boxes[0], proposals[0])
    with pytest.raises(ValueError, match="scoring must be one of"):
        DetectorConfig(scoring="best")


def test_whitening_modes(prepared_root):
    plain = GraspViews(prepared_root / "val", None, "none", 19)
    white = GraspViews(prepared_root / "val", None, "labels", 19)
    assert (white.images == 255).float().mean() > (plain.images == 255).float().mean() + 0.5
    with pytest.raises(ValueError, match="segment stage"):
        GraspViews(prepared_root / "val", None, "predicted", 19)


def test_predicted_whitening_is_the_segment_stages_whitened_view(prepared_root, tmp_path):
    torch.manual_seed(0)
    segmenter = Segmenter(SegmenterConfig(encoder="vgg11", width=0.25, decoder_channels=(8, 8, 16, 16), inputs="rgbh"))
    segment_part(segmenter, prepared_root / "val", tmp_path / "val")
    views = GraspViews(prepared_root / "val", tmp_path / "val", "predicted", 19)
    written = np.stack([read_rgb(tmp_path / "val" / "images" / f"{r.key}.png") for r in views.records])
    assert np.array_equal(views.images.permute(0, 2, 3, 1).numpy(), written)


def test_appearance_changes_the_object_not_the_white_background_nor_the_grasps(prepared_root):
    appearance = AppearanceConfig(hue=40, saturation=0.3, brightness=0.3, contrast=0.3, gamma=0.3, noise=0.5)
    plain = GraspViews(prepared_root / "train", None, "labels", 19)
    changed = GraspViews(prepared_root / "train", None, "labels", 19, appearance, seed=3)
    image, target, _ = changed[1]
    off_object = ~read_mask(prepared_root / "train" / "masks" / f"{changed.records[1].key}.png")
    assert (image[:, torch.from_numpy(off_object)] == 1.0).all()  # whitened after the change, as at test time
    assert not torch.equal(image, plain[1][0])
    torch.testing.assert_close(target, plain[1][1])
    assert torch.equal(GraspViews(prepared_root / "train", None, "labels", 19, appearance, seed=3)[1][0], image)
    changed.appearance.epoch = 1
    assert not torch.equal(changed[1][0], image)  # drawn anew each epoch
    whole, as_it_is = (GraspViews(prepared_root / "train", None, "none", 19, a, seed=3) for a in (appearance, None))
    background = torch.from_numpy(off_object)
    assert not torch.equal(whole[1][0][:, background], as_it_is[1][0][:, background])  # the table changes too


def test_tiny_training_lowers_the_loss_and_registers(prepared_root, mlflow_root, tmp_path):
    torch.manual_seed(0)
    datamodule = GraspDataModule(prepared_root, None, "labels", "labels", bins=19, batch_size=3)
    module = GraspLitModule(model=TINY, lr=1e-3)
    datamodule.setup()
    images, targets, _ = next(iter(datamodule.train_dataloader()))
    module.train()
    before = sum(module.model(images, targets).values()).item()
    result = fit(
        module,
        datamodule,
        tmp_path / "checkpoints",
        {"tiny": True},
        TrainerConfig(),
        max_epochs=2,
        monitor=MONITOR,
        make_logger=lambda run_id: make_logger(mlflow_root, GRASP, "test", {"git_commit": "x"}, run_id),
    )
    module.train()
    after = sum(module.model(images, targets).values()).item()
    assert after < before

    run = use_store(mlflow_root).get_run(result.run_id)
    assert {"train/loss_epoch", "val/accuracy", "val/top1_jaccard", MONITOR, "train/loss_classifier"} <= set(
        run.data.metrics
    )
    best = GraspLitModule.load_from_checkpoint(result.best_checkpoint, map_location="cpu").eval()
    version = register_pytorch_model(mlflow_root, result.run_id, best.model, GRASP)
    loaded = mlflow.pytorch.load_model(f"models:/{GRASP}/{version.version}").eval()
    # The detector's environment names torchvision (MLflow's inference of it did not).
    requirements = mlflow.pyfunc.get_model_dependencies(f"models:/{GRASP}/{version.version}")
    assert {"torch", "torchvision"} <= set(Path(requirements).read_text().split())
    val = datamodule.val_set
    inputs = [val[i][0] for i in range(len(val))]
    with torch.no_grad():
        ours = [decode_detections(d) for d in best.model(inputs)]
        theirs = [decode_detections(d) for d in loaded(inputs)]
    assert [[s.grasp for s in d] for d in ours] == [[s.grasp for s in d] for d in theirs]


def test_the_epoch_kept_is_the_most_accurate_and_of_tied_ones_the_nearest_to_the_labels():
    # Each view's top-1 Jaccard with its nearest label at the angle: above 0.25, a success.
    one_view_more = validation_figures(np.array([0.26] * 5 + [0.0] * 3))
    nearer = validation_figures(np.array([1.0] * 4 + [0.25] * 4))
    farther = validation_figures(np.array([0.3] * 4 + [0.0] * 4))
    assert [f["val/accuracy"] for f in (one_view_more, nearer, farther)] == [5 / 8, 4 / 8, 4 / 8]
    assert nearer["val/top1_jaccard"] == pytest.approx(0.625)
    assert one_view_more[MONITOR] > nearer[MONITOR] > farther[MONITOR] > farther["val/accuracy"]
    assert validation_figures(np.array([]))[MONITOR] == 0.0


def test_non_finite_loss_stops_training(prepared_root):
    module = GraspLitModule(model=TINY, loss_weights={"loss_classifier": float("nan")})
    datamodule = GraspDataModule(prepared_root, None, "labels", "labels", bins=19, batch_size=3)
    datamodule.setup()
    with pytest.raises(FloatingPointError, match="non-finite training loss"):
        module.training_step(next(iter(datamodule.train_dataloader())), 0)


def test_targets_of_grasp_lists():
    labels, boxes = to_detection_targets(as_array([Grasp(10, 10, 45, 20, 6)]))
    assert labels.tolist() == [15] and boxes.tolist() == [[0.0, 7.0, 20.0, 13.0]]


def test_what_is_trainable_decides_the_epochs_and_a_heads_only_training_leaves_the_backbone(prepared_root, tmp_path):
    assert training_epochs("all", 4, 1, fine_tuning=True) == (4, 1)
    assert training_epochs("none", 4, 1, fine_tuning=True) == (0, 0)
    with pytest.raises(ValueError, match="init_from"):
        training_epochs("none", 4, 1, fine_tuning=False)  # nothing would ever train the random weights
    with pytest.raises(ValueError, match="trainable"):
        training_epochs("backbone", 4, 1, fine_tuning=True)

    epochs, frozen = training_epochs("heads", 2, 0, fine_tuning=True)
    torch.manual_seed(0)
    module = GraspLitModule(model=TINY, lr=1e-3)
    start = {name: p.detach().clone() for name, p in module.model.named_parameters()}
    datamodule = GraspDataModule(prepared_root, None, "labels", "labels", bins=19, batch_size=3)
    callbacks = (FreezeFirstEpochs("model.backbone", frozen),)
    fit(module, datamodule, tmp_path, {}, TrainerConfig(), epochs, MONITOR, callbacks=callbacks, keep="last")
    moved = {name for name, p in module.model.named_parameters() if not torch.equal(p, start[name])}
    convolutions = {f"{name}.weight" for name, part in module.model.named_modules() if isinstance(part, nn.Conv2d)}
    convolutions = {name for name in convolutions if name.startswith("backbone.")}
    assert convolutions and not moved & convolutions  # frozen both epochs (the batch norms adapt)
    assert any(name.startswith("roi_heads.") for name in moved)


@pytest.mark.slow  # two trainings, about a minute
def test_same_seed_same_training(prepared_root, tmp_path):
    # On the same machine and thread count CPU training is deterministic: seeded runs agree to
    # float precision (across machines, expect agreement within a point or two of accuracy).
    def train(folder: str) -> tuple[dict, float]:
        L.seed_everything(3, workers=True)
        module = GraspLitModule(model=TINY, lr=1e-3)
        datamodule = GraspDataModule(prepared_root, None, "labels", "labels", bins=19, batch_size=3)
        fit(module, datamodule, tmp_path / folder, {"run": folder}, TrainerConfig(), 2, "val/accuracy")
        return module.model.state_dict(), float(module.trainer.callback_metrics["val/accuracy"])

    (first, first_accuracy), (second, second_accuracy) = train("a"), train("b")
    assert first_accuracy == second_accuracy
    for name, tensor in first.items():
        torch.testing.assert_close(tensor, second[name], rtol=1e-5, atol=1e-6, msg=name)


def test_module_from_the_stage_settings_takes_its_own_keys():
    settings = {
        "model": TINY,
        "lr": 0.002,
        "weight_decay": 0.01,
        "optimizer": "sgd",
        "warmup_steps": 7,
        "loss_weights": {"loss_box_reg": 2.0},
        "max_epochs": 3,  # the trainer's, not the module's
        "seed": 0,
    }
    module = GraspLitModule.from_settings(settings, view={"size": 160})
    explicit = GraspLitModule(
        model=TINY, view={"size": 160}, lr=0.002, weight_decay=0.01, optimizer="sgd", warmup_steps=7,
        loss_weights={"loss_box_reg": 2.0},
    )  # fmt: skip
    assert dict(module.hparams) == dict(explicit.hparams)
    assert module.hparams.lr == 0.002 and module.hparams.optimizer == "sgd" and module.hparams.view == {"size": 160}
    assert module.loss_weights["loss_box_reg"] == 2.0 and "max_epochs" not in module.hparams


def test_module_from_settings_refuses_settings_without_its_keys():
    with pytest.raises(KeyError, match="lr"):
        GraspLitModule.from_settings({"model": TINY, "weight_decay": 0.0})
