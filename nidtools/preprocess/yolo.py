"""YOLO instance segmentation through onnxruntime, read generically from an Ultralytics export.

An Ultralytics ``-seg`` ONNX export has one input ``(1, 3, h, w)`` (RGB / 255,
letterboxed with grey 114) and two outputs:

* ``output0`` ``(1, 4 + nc + nm, A)``: per anchor a box ``(cx, cy, w, h)`` in input
  pixels, ``nc`` class scores and ``nm`` mask coefficients;
* ``output1`` ``(1, nm, mh, mw)``: mask prototypes; an instance's mask is
  ``sigmoid(coefficients @ prototypes)``, cropped to its box.

Class names, input size and stride come from the model's metadata (``names``,
``imgsz``, ``stride``), so any export size and class set works. Decoding follows
Ultralytics' predictor: confidence threshold on the best class, per-class NMS,
at most ``max_detections``. Masks are resampled from prototype space straight to
the original image with one bilinear warp (undoing the letterbox) and thresholded
there, then cropped to the box.
"""

from __future__ import annotations

import ast
import logging
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from nidtools.artifacts.base import sha256_file
from nidtools.artifacts.frames import DETECTION_DTYPE
from nidtools.config import AtLeastOne, Count, PreprocessConfig, Share
from nidtools.errors import ConfigError, ModelError
from nidtools.geometry import check_shape
from nidtools.preprocess.segmentation import Segmentation, SegmenterBackend

log = logging.getLogger(__name__)

#: COCO class names that count as dynamic by default: people, animals, vehicles.
DEFAULT_DYNAMIC_CLASSES: tuple[str, ...] = (
    "person",
    "bicycle",
    "car",
    "motorcycle",
    "airplane",
    "bus",
    "train",
    "truck",
    "boat",
    "bird",
    "cat",
    "dog",
    "horse",
    "sheep",
    "cow",
    "elephant",
    "bear",
    "zebra",
    "giraffe",
)


@dataclass
class YoloConfig:
    """The YOLO instance-segmentation network (an Ultralytics ONNX export)."""

    model: str | None = None
    """Path of the ``.onnx`` file; required when ``segmenter: yolo``."""
    conf_threshold: Share = 0.25
    iou_threshold: Share = 0.7
    """NMS IoU threshold (per class), the Ultralytics default."""
    max_detections: AtLeastOne = 300
    mask_threshold: Share = 0.5
    dynamic_classes: list[str] = field(default_factory=lambda: list(DEFAULT_DYNAMIC_CLASSES))
    """Class names (from the model's metadata) whose masks count as dynamic."""
    dequantize: bool = True
    """Rewrite dynamically quantised convolutions (ConvInteger) to float Conv at load
    time, in memory: the same masks at several times the speed on a CPU."""
    threads: Count = 0
    """onnxruntime intra-op threads; 0 = the stage's (``preprocess.threads``)."""


# COCO-80 in Ultralytics order ("~" joins multi-word names), for exports without metadata.
_COCO80 = [
    n.replace("~", " ")
    for n in (
        "person bicycle car motorcycle airplane bus train truck boat traffic~light fire~hydrant "
        "stop~sign parking~meter bench bird cat dog horse sheep cow elephant bear zebra giraffe "
        "backpack umbrella handbag tie suitcase frisbee skis snowboard sports~ball kite "
        "baseball~bat baseball~glove skateboard surfboard tennis~racket bottle wine~glass cup "
        "fork knife spoon bowl banana apple sandwich orange broccoli carrot hot~dog pizza donut "
        "cake chair couch potted~plant bed dining~table toilet tv laptop mouse remote keyboard "
        "cell~phone microwave oven toaster sink refrigerator book clock vase scissors teddy~bear "
        "hair~drier toothbrush"
    ).split()
]


@dataclass(frozen=True)
class Letterbox:
    """How an image was fitted into the network input: ``input = image * scale + pad``."""

    scale: float
    pad_x: int
    pad_y: int
    input_w: int
    input_h: int


def letterbox(image_rgb: np.ndarray, input_hw: tuple[int, int]) -> tuple[np.ndarray, Letterbox]:
    """Resize keeping aspect ratio and pad with grey 114, centred (as Ultralytics).

    Returns:
        ``(blob, lb)``: (1, 3, h, w) float32 RGB in [0, 1], and the transform.
    """
    h_in, w_in = input_hw
    H, W = image_rgb.shape[:2]
    r = min(h_in / H, w_in / W)
    new_w, new_h = round(W * r), round(H * r)
    dw, dh = (w_in - new_w) / 2, (h_in - new_h) / 2
    resized = (
        image_rgb
        if (new_w, new_h) == (W, H)
        else cv2.resize(image_rgb, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
    )
    top, bottom = round(dh - 0.1), round(dh + 0.1)
    left, right = round(dw - 0.1), round(dw + 0.1)
    padded = cv2.copyMakeBorder(
        resized, top, bottom, left, right, cv2.BORDER_CONSTANT, value=(114, 114, 114)
    )
    blob = padded.transpose(2, 0, 1)[None].astype(np.float32) * np.float32(1 / 255)
    return np.ascontiguousarray(blob), Letterbox(r, left, top, w_in, h_in)


def nms_per_class(
    boxes_xyxy: np.ndarray,
    scores: np.ndarray,
    class_ids: np.ndarray,
    iou_threshold: float,
    max_keep: int,
) -> np.ndarray:
    """Indices kept by greedy per-class NMS, best score first.

    Args:
        boxes_xyxy: (N, 4) pixels. scores: (N,). class_ids: (N,) int.
    """
    if len(boxes_xyxy) == 0:
        return np.zeros(0, dtype=np.int64)
    # Shift each class far apart so one pass handles all classes (Ultralytics' trick).
    offset = class_ids.astype(np.float64)[:, None] * (boxes_xyxy.max() + 1.0)
    b = boxes_xyxy.astype(np.float64) + offset
    area = (b[:, 2] - b[:, 0]).clip(0) * (b[:, 3] - b[:, 1]).clip(0)
    order = np.argsort(-scores, kind="stable")
    keep: list[np.intp] = []  # indices into boxes_xyxy
    while order.size and len(keep) < max_keep:  # one iteration per kept box
        i = order[0]
        keep.append(i)
        rest = order[1:]
        w = (np.minimum(b[i, 2], b[rest, 2]) - np.maximum(b[i, 0], b[rest, 0])).clip(0)
        h = (np.minimum(b[i, 3], b[rest, 3]) - np.maximum(b[i, 1], b[rest, 1])).clip(0)
        inter = w * h
        iou = inter / np.maximum(area[i] + area[rest] - inter, 1e-12)
        order = rest[iou <= iou_threshold]
    return np.asarray(keep, dtype=np.int64)


def decode_output(
    preds: np.ndarray,
    protos: np.ndarray,
    lb: Letterbox,
    image_hw: tuple[int, int],
    num_classes: int,
    dynamic_ids: np.ndarray,
    conf_threshold: float,
    iou_threshold: float,
    max_detections: int,
    mask_threshold: float,
) -> Segmentation:
    """Detections and the union of dynamic-class instance masks from raw outputs.

    Args:
        preds: (1, 4 + nc + nm, A) network output 0.
        protos: (1, nm, mh, mw) network output 1.
        lb: the letterbox that made the input.
        image_hw: (H, W) of the original image.
        dynamic_ids: class ids whose masks count as dynamic.

    Returns:
        :class:`Segmentation` in original-image pixels (only dynamic classes get masks;
        every class is reported in ``detections``).
    """
    check_shape(preds, (1, None, None), "output0")
    check_shape(protos, (1, None, None, None), "output1")
    nm = protos.shape[1]
    p = preds[0].T  # (A, 4 + nc + nm)
    scores_all = p[:, 4 : 4 + num_classes]
    cls = np.argmax(scores_all, axis=1)
    conf = scores_all[np.arange(len(p)), cls]
    cand = np.nonzero(conf > conf_threshold)[0]
    H, W = image_hw
    empty = Segmentation(np.zeros((H, W), dtype=bool), np.zeros(0, dtype=DETECTION_DTYPE))
    if cand.size == 0:
        return empty
    cxcywh = p[cand, :4].astype(np.float64)
    boxes = np.concatenate(
        [cxcywh[:, :2] - cxcywh[:, 2:] / 2, cxcywh[:, :2] + cxcywh[:, 2:] / 2], 1
    )
    keep = nms_per_class(boxes, conf[cand], cls[cand], iou_threshold, max_detections)
    sel = cand[keep]
    boxes = boxes[keep]
    # Input pixels -> original image pixels.
    boxes[:, [0, 2]] = ((boxes[:, [0, 2]] - lb.pad_x) / lb.scale).clip(0, W)
    boxes[:, [1, 3]] = ((boxes[:, [1, 3]] - lb.pad_y) / lb.scale).clip(0, H)
    det = np.zeros(len(sel), dtype=DETECTION_DTYPE)
    det["class_id"] = cls[sel]
    det["confidence"] = conf[sel]
    det["box_xyxy"] = boxes
    is_dyn = np.isin(cls[sel], dynamic_ids)
    det["dynamic"] = is_dyn
    mask = np.zeros((H, W), dtype=bool)
    if is_dyn.any():
        coef = p[sel[is_dyn], 4 + num_classes : 4 + num_classes + nm]  # (K, nm)
        mh, mw = protos.shape[2:]
        logits = (coef @ protos[0].reshape(nm, -1)).reshape(-1, mh, mw)  # (K, mh, mw)
        sx, sy = mw / lb.input_w, mh / lb.input_h
        # With pixel centres at integer indices: input index = (x + 0.5) * s - 0.5 + pad,
        # prototype index = (input index + 0.5) * mw / w - 0.5.
        r = lb.scale
        M = np.array(
            [
                [r * sx, 0, (0.5 * r + lb.pad_x) * sx - 0.5],
                [0, r * sy, (0.5 * r + lb.pad_y) * sy - 0.5],
            ],
            dtype=np.float64,
        )
        level = float(np.log(mask_threshold / (1 - mask_threshold)))  # sigmoid(x) > t
        for logit, box in zip(logits, boxes[is_dyn], strict=True):
            x0, y0 = int(np.floor(box[0])), int(np.floor(box[1]))
            x1, y1 = int(np.ceil(box[2])), int(np.ceil(box[3]))
            if x1 <= x0 or y1 <= y0:
                continue
            # Warp only the box's region: shift the map so the output starts at (x0, y0).
            Mb = M.copy()
            Mb[:, 2] += M[:, :2] @ np.array([x0, y0], dtype=np.float64)
            region = cv2.warpAffine(
                logit.astype(np.float32),
                Mb,
                (x1 - x0, y1 - y0),
                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                borderMode=cv2.BORDER_REPLICATE,
            )
            # Crop to the box: pixel centres (index + 0.5 in box coordinates) inside it.
            xs = np.arange(x0, x1) + 0.5
            ys = np.arange(y0, y1) + 0.5
            inside = ((ys >= box[1]) & (ys < box[3]))[:, None] & ((xs >= box[0]) & (xs < box[2]))[
                None
            ]
            mask[y0:y1, x0:x1] |= (region > level) & inside
    return Segmentation(mask, det)


def _parse_meta(meta: dict[str, str], key: str):
    if key not in meta:
        return None
    try:
        return ast.literal_eval(meta[key])
    except (ValueError, SyntaxError):
        return meta[key]


class YoloSegmenter:
    """A YOLO-seg ONNX model ready to run; call it on RGB images.

    Raises:
        ModelError: the file is missing, not ONNX, or not a YOLO segmentation export.
        ConfigError: a configured dynamic class is not among the model's classes.
    """

    name = "yolo"

    def __init__(self, model_path: Path, cfg: YoloConfig):
        import onnx
        import onnxruntime as ort

        from nidtools.preprocess.onnx_dequant import dequantize_conv_integer

        path = Path(model_path)
        if not path.is_file():
            raise ModelError(f"model file {path} does not exist")
        try:
            model = onnx.load(str(path))
        except Exception as exc:  # onnx raises DecodeError/ValueError/... on junk
            raise ModelError(f"{path} is not an ONNX model ({type(exc).__name__})") from None
        if not model.graph.node:
            raise ModelError(f"{path} is not an ONNX model (it holds no graph)")
        self.model_path = str(path.resolve())
        self.model_sha256 = sha256_file(path)
        meta = {p.key: p.value for p in model.metadata_props}
        self._check_io(model, path)
        out0 = [d.dim_value for d in model.graph.output[0].type.tensor_type.shape.dim]
        out1 = [d.dim_value for d in model.graph.output[1].type.tensor_type.shape.dim]
        nm = out1[1] if out1[1] > 0 else None
        names = _parse_meta(meta, "names")
        if isinstance(names, dict):
            self.class_names = [str(names[k]) for k in sorted(names)]
        elif isinstance(names, list):
            self.class_names = [str(n) for n in names]
        else:
            nc = out0[1] - 4 - (nm or 32) if out0[1] > 0 else 80
            if nc != 80:
                raise ModelError(f"{path} has no class names in its metadata and {nc} classes")
            log.warning("%s has no class names in its metadata; assuming COCO's 80", path)
            self.class_names = list(_COCO80)
        self.num_classes = len(self.class_names)
        if out0[1] > 0 and nm is not None and out0[1] != 4 + self.num_classes + nm:
            raise ModelError(
                f"{path}: output0 has {out0[1]} channels, expected 4 + {self.num_classes} "
                f"classes + {nm} mask coefficients"
            )
        in_dims = [d.dim_value for d in model.graph.input[0].type.tensor_type.shape.dim]
        imgsz = _parse_meta(meta, "imgsz")
        if isinstance(imgsz, (list, tuple)) and len(imgsz) == 2:
            self.input_hw = (int(imgsz[0]), int(imgsz[1]))
        elif isinstance(imgsz, int):
            self.input_hw = (imgsz, imgsz)
        elif in_dims[2] > 0 and in_dims[3] > 0:
            self.input_hw = (in_dims[2], in_dims[3])
        else:
            self.input_hw = (640, 640)
        self.stride = int(_parse_meta(meta, "stride") or 32)
        unknown = [c for c in cfg.dynamic_classes if c not in self.class_names]
        if unknown:
            raise ConfigError(
                f"dynamic class(es) {', '.join(map(repr, unknown))} are not classes of {path.name}"
            )
        self.dynamic_ids = np.array(
            [self.class_names.index(c) for c in cfg.dynamic_classes], dtype=np.int64
        )
        self.masked_classes = tuple(cfg.dynamic_classes)
        self.cfg = cfg
        self.n_dequantized = 0
        if cfg.dequantize:
            model, self.n_dequantized = dequantize_conv_integer(model)
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.log_severity_level = 3
        if cfg.threads > 0:
            options.intra_op_num_threads = cfg.threads
        options.inter_op_num_threads = 1
        # Idle pool threads sleep instead of spinning: a spinning pool takes the CPU
        # from the work of a job beside it (nidtools/threads.py).
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        try:
            self._session = ort.InferenceSession(
                model.SerializeToString(), options, providers=["CPUExecutionProvider"]
            )
        except Exception as exc:  # onnxruntime's own exception types
            raise ModelError(
                f"onnxruntime cannot load {path}: {str(exc).splitlines()[0]}"
            ) from None
        self._input_name = self._session.get_inputs()[0].name

    @staticmethod
    def _check_io(model, path: Path) -> None:
        ins, outs = model.graph.input, model.graph.output
        init_names = {i.name for i in model.graph.initializer}
        real_inputs = [i for i in ins if i.name not in init_names]
        ranks = [len(o.type.tensor_type.shape.dim) for o in outs]
        if len(real_inputs) != 1 or len(real_inputs[0].type.tensor_type.shape.dim) != 4:
            raise ModelError(
                f"{path} is not a YOLO segmentation model: expected one (1, 3, h, w) input"
            )
        if len(outs) != 2 or ranks != [3, 4]:
            got = ", ".join(f"{o.name} (rank {r})" for o, r in zip(outs, ranks, strict=True))
            raise ModelError(
                f"{path} is not a YOLO segmentation export: expected outputs (1, 4+nc+nm, A) and "
                f"(1, nm, mh, mw), got {got or 'none'}"
            )

    def __call__(self, color_rgb: np.ndarray, name: str = "") -> Segmentation:
        """Segment one (H, W, 3) uint8 RGB image."""
        check_shape(color_rgb, (None, None, 3), "color_rgb")
        blob, lb = letterbox(color_rgb, self.input_hw)
        preds, protos = self._session.run(None, {self._input_name: blob})[:2]
        c = self.cfg
        return decode_output(
            preds,
            protos,
            lb,
            color_rgb.shape[:2],
            self.num_classes,
            self.dynamic_ids,
            c.conf_threshold,
            c.iou_threshold,
            c.max_detections,
            c.mask_threshold,
        )


def from_config(
    settings: YoloConfig, cfg: PreprocessConfig, dataset_root: Path, undistorter, threads: int
) -> YoloSegmenter:
    """The ``yolo`` backend (:data:`nidtools.preprocess.segmenter.BACKENDS`): the model of
    ``preprocess.yolo.model`` on the stage's threads unless ``preprocess.yolo.threads``
    says otherwise."""
    if not settings.model:
        raise ConfigError(
            "segmenter 'yolo' needs a model: pass --model FILE (an Ultralytics YOLO-seg ONNX "
            "export) or choose --segmenter masks or none"
        )
    return YoloSegmenter(
        Path(settings.model), replace(settings, threads=settings.threads or threads)
    )


BACKEND = SegmenterBackend(YoloConfig, from_config, takes_model=True)
