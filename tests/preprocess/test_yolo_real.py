"""The shipped YOLOv8n-seg model on real TUM frames (skipped without ../shared)."""

import cv2
import numpy as np
import pytest

from nidtools.config import resolve_config
from nidtools.datasets import open_sequence
from nidtools.imageio import read_mask
from nidtools.preprocess.depth_revision import revise_depth
from nidtools.preprocess.refine import refine_mask
from nidtools.preprocess.yolo import YoloConfig, YoloSegmenter


@pytest.fixture(scope="module")
def segmenter(yolo_model):
    return YoloSegmenter(yolo_model, YoloConfig())


def _frames(root):
    cfg = resolve_config(["tum"])
    seq = open_sequence(root, cfg.dataset)
    rev = cfg.preprocess.depth_revision
    for frame in seq:
        people = read_mask(root / "maskrcnn_masks" / f"{frame.name}.png") == 0  # 0 marks people
        yield (
            frame,
            revise_depth(frame.depth_m, rev.tau1_m, rev.min_depth_m, rev.max_depth_m),
            people,
        )


def _iou(a, b):
    return (a & b).sum() / (a | b).sum()


def test_quantized_weights_are_rewritten(segmenter):
    assert segmenter.n_dequantized == 76  # every ConvInteger of the export


def test_both_people_masked_on_every_frame_with_depth(segmenter, fr3_walking_xyz):
    n = 0
    for frame, depth, people in _frames(fr3_walking_xyz):
        n += 1
        seg = segmenter(frame.color_rgb)
        persons = seg.detections[
            seg.detections["class_id"] == segmenter.class_names.index("person")
        ]
        assert len(persons) >= 2 and (persons["confidence"] > 0.8).sum() >= 2
        # Each person of the reference (a connected blob) is mostly inside our mask.
        n_blobs, labels, stats, _ = cv2.connectedComponentsWithStats(people.astype(np.uint8))
        big = [k for k in range(1, n_blobs) if stats[k, cv2.CC_STAT_AREA] > 5000]
        assert len(big) == 2
        for k in big:
            # Measured: 0.85 and 0.75 (frame 1), 0.97 and 0.99 (frame 2); the reference is
            # another network's output, not ground truth.
            assert seg.mask[labels == k].mean() > 0.7
        raw_iou = _iou(seg.mask, people)
        refined_iou = _iou(refine_mask(seg.mask, depth, 5), people)
        assert raw_iou >= 0.75, (frame.name, raw_iou)
        assert refined_iou >= raw_iou, (frame.name, raw_iou, refined_iou)
    assert n == 2


def test_rewrite_keeps_the_shipped_masks(yolo_model, segmenter, fr3_walking_xyz):
    shipped = YoloSegmenter(yolo_model, YoloConfig(dequantize=False))
    assert shipped.n_dequantized == 0
    for frame, _, _ in _frames(fr3_walking_xyz):
        a, b = segmenter(frame.color_rgb), shipped(frame.color_rgb)
        assert _iou(a.mask, b.mask) > 0.95
        assert len(a.detections) == pytest.approx(len(b.detections), abs=2)


def test_any_input_image_size(segmenter, fr3_walking_xyz):
    frame, _, people = next(_frames(fr3_walking_xyz))
    small = cv2.resize(frame.color_rgb, (320, 240), interpolation=cv2.INTER_AREA)
    seg = segmenter(small)
    assert seg.mask.shape == (240, 320)
    ref = cv2.resize(people.astype(np.uint8), (320, 240), interpolation=cv2.INTER_NEAREST) > 0
    assert _iou(seg.mask, ref) > 0.7
