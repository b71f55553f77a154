import numpy as np
import onnx
import onnxruntime as ort
import pytest

from nidtools.errors import ConfigError, ModelError
from nidtools.preprocess.onnx_dequant import dequantize_conv_integer
from nidtools.preprocess.yolo import YoloConfig, YoloSegmenter, letterbox, nms_per_class
from tests.helpers.onnx_graphs import constant_yolo_model, float_conv_model, single_output_model

NC, NM, A = 2, 2, 4


def _outputs(proto_split_col=None):
    """Anchors (input pixels of a 64x64 input): two overlapping persons, a chair, noise."""
    o = np.zeros((1, 4 + NC + NM, A), np.float32)
    o[0, :4, 0] = [20, 30, 16, 20]  # person, box x 12..28, y 20..40
    o[0, 4, 0] = 0.9
    o[0, 6:, 0] = [1, 0]
    o[0, :4, 1] = [21, 30, 16, 20]  # near-duplicate person: suppressed by NMS
    o[0, 4, 1] = 0.8
    o[0, 6:, 1] = [1, 0]
    o[0, :4, 2] = [44, 30, 10, 10]  # chair (not dynamic), overlapping nothing
    o[0, 4:6, 2] = [0.1, 0.6]
    o[0, 6:, 2] = [0, 1]
    o[0, :4, 3] = [50, 50, 8, 8]  # below the confidence threshold
    o[0, 4, 3] = 0.1
    protos = np.full((1, NM, 16, 16), 10.0, np.float32)
    if proto_split_col is not None:
        protos[0, 0, :, proto_split_col:] = -10.0
    return o, protos


@pytest.fixture
def tiny_model(tmp_path):
    o, p = _outputs()
    return constant_yolo_model(tmp_path / "tiny.onnx", o, p)


def test_reads_metadata(tiny_model):
    seg = YoloSegmenter(tiny_model, YoloConfig(dynamic_classes=["person"]))
    assert seg.class_names == ["person", "chair"]
    assert seg.input_hw == (64, 64) and seg.stride == 32
    assert seg.model_sha256 and len(seg.model_sha256) == 64


def test_decodes_boxes_nms_and_box_cropped_masks(tiny_model):
    seg = YoloSegmenter(tiny_model, YoloConfig(dynamic_classes=["person"]))
    image = np.zeros((96, 128, 3), np.uint8)  # letterbox: scale 0.5, 8 px pad top and bottom
    out = seg(image)
    det = out.detections
    assert det["class_id"].tolist() == [0, 1]  # the duplicate person and the noise are gone
    np.testing.assert_allclose(det["confidence"], [0.9, 0.6], rtol=1e-6)
    np.testing.assert_allclose(
        det["box_xyxy"][0], [24, 24, 56, 64]
    )  # ((x - 0) / 0.5, (y - 8) / 0.5)
    np.testing.assert_allclose(det["box_xyxy"][1], [78, 34, 98, 54])
    assert det["dynamic"].tolist() == [1, 0]
    expected = np.zeros((96, 128), bool)
    expected[24:64, 24:56] = True  # prototypes are all positive: the mask is the box
    np.testing.assert_array_equal(out.mask, expected)


def test_mask_follows_prototypes_through_the_letterbox(tmp_path):
    o, p = _outputs(proto_split_col=5)  # prototype columns >= 5 are background
    model = constant_yolo_model(tmp_path / "split.onnx", o, p)
    out = YoloSegmenter(model, YoloConfig(dynamic_classes=["person"]))(
        np.zeros((96, 128, 3), np.uint8)
    )
    # The logit crosses 0 halfway between prototype columns 4 and 5, i.e. at input
    # x = 20, i.e. at original x = 40: columns 24..39 of the box stay.
    expected = np.zeros((96, 128), bool)
    expected[24:64, 24:40] = True
    np.testing.assert_array_equal(out.mask, expected)


def test_dynamic_classes_are_configurable(tiny_model):
    out = YoloSegmenter(tiny_model, YoloConfig(dynamic_classes=["chair"]))(
        np.zeros((96, 128, 3), np.uint8)
    )
    assert out.detections["dynamic"].tolist() == [0, 1]
    assert out.mask[34:54, 78:98].all() and out.mask.sum() == 20 * 20
    with pytest.raises(ConfigError, match="'giraffe' are not classes"):
        YoloSegmenter(tiny_model, YoloConfig(dynamic_classes=["giraffe"]))


def test_confidence_threshold(tiny_model):
    out = YoloSegmenter(tiny_model, YoloConfig(dynamic_classes=["person"], conf_threshold=0.7))(
        np.zeros((96, 128, 3), np.uint8)
    )
    assert out.detections["class_id"].tolist() == [0]


def test_letterbox_geometry():
    blob, lb = letterbox(np.zeros((480, 640, 3), np.uint8), (320, 320))
    assert blob.shape == (1, 3, 320, 320) and blob.dtype == np.float32
    assert (lb.scale, lb.pad_x, lb.pad_y) == (0.5, 0, 40)
    assert blob[0, :, 0, 0] == pytest.approx(114 / 255)  # grey padding
    assert blob[0, :, 100, 100] == pytest.approx(0.0)
    _, lb = letterbox(np.zeros((100, 50, 3), np.uint8), (64, 96))
    assert lb.scale == pytest.approx(0.64) and lb.pad_y == 0 and lb.pad_x == 32


def test_nms_is_per_class():
    boxes = np.array([[0, 0, 10, 10], [1, 1, 10, 10], [0, 0, 10, 10]], float)
    keep = nms_per_class(boxes, np.array([0.9, 0.8, 0.7]), np.array([0, 0, 1]), 0.5, 300)
    assert keep.tolist() == [0, 2]


def test_not_onnx_and_wrong_outputs(tmp_path):
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"this is not a protobuf" * 10)
    with pytest.raises(ModelError, match="not an ONNX model"):
        YoloSegmenter(junk, YoloConfig())
    with pytest.raises(ModelError, match="not a YOLO segmentation export"):
        YoloSegmenter(single_output_model(tmp_path / "relu.onnx"), YoloConfig())
    with pytest.raises(ModelError, match="does not exist"):
        YoloSegmenter(tmp_path / "missing.onnx", YoloConfig())
    o, p = _outputs()
    bad = constant_yolo_model(
        tmp_path / "bad.onnx", o, p, names={0: "person", 1: "chair", 2: "cat"}
    )
    with pytest.raises(ModelError, match="expected 4 \\+ 3 classes \\+ 2 mask coefficients"):
        YoloSegmenter(bad, YoloConfig(dynamic_classes=["person"]))


def test_dequantize_rewrites_conv_integer_and_keeps_outputs(tmp_path):
    from onnxruntime.quantization import QuantType, quantize_dynamic

    f = float_conv_model(tmp_path / "float.onnx")
    q = tmp_path / "int8.onnx"
    quantize_dynamic(str(f), str(q), weight_type=QuantType.QInt8, op_types_to_quantize=["Conv"])
    quantized = onnx.load(str(q))
    assert sum(n.op_type == "ConvInteger" for n in quantized.graph.node) == 2
    rewritten, n = dequantize_conv_integer(quantized)
    assert n == 2
    ops = [node.op_type for node in rewritten.graph.node]
    assert (
        "ConvInteger" not in ops and "DynamicQuantizeLinear" not in ops and ops.count("Conv") == 2
    )
    onnx.checker.check_model(rewritten)
    x = np.random.default_rng(1).normal(size=(1, 3, 16, 16)).astype(np.float32)

    def run(model):
        blob = model if isinstance(model, bytes) else model.SerializeToString()
        return ort.InferenceSession(blob, providers=["CPUExecutionProvider"]).run(None, {"x": x})[0]

    y_float, y_q, y_deq = run(onnx.load(str(f))), run(quantized), run(rewritten)
    scale = np.abs(y_float).max()
    # The rewrite keeps the int8 weights but not the activation rounding: it is at
    # least as close to the float network as the quantized model is.
    assert np.abs(y_deq - y_float).max() <= np.abs(y_q - y_float).max() + 1e-6
    assert np.abs(y_deq - y_float).max() < 0.05 * scale
    assert np.abs(y_deq - y_q).max() < 0.1 * scale
    assert (
        sum(node.op_type == "ConvInteger" for node in quantized.graph.node) == 2
    )  # input untouched


def test_dequantize_leaves_float_models_alone(tmp_path):
    model = onnx.load(str(float_conv_model(tmp_path / "f.onnx")))
    out, n = dequantize_conv_integer(model)
    assert n == 0 and [x.op_type for x in out.graph.node] == [x.op_type for x in model.graph.node]
