"""Convert MediaPipe's BlazePose networks (TFLite, from the mediapipe 0.10.21 wheel) to ONNX, once.

Run by a maintainer, never at install; the results are committed in ``mocanet_anim/pose/models/``.
It needs a scratch environment with the TFLite flatbuffer reader and a TFLite interpreter (for the
weights, which the files store as float16 and partly sparse) and onnx / onnxruntime to check::

    python3 -m venv .convert-venv
    .convert-venv/bin/pip install tflite ai-edge-litert onnx onnxruntime
    .convert-venv/bin/python tools/convert_blazepose.py \\
        --tflite-dir .venv/lib/python3.11/site-packages/mediapipe/modules \\
        --out mocanet_anim/pose/models

(``tflite2onnx`` 0.4.1 stops at the detector's ``DENSIFY`` op, hence this small converter for the
12 op types the two networks use.) The weights are taken from the interpreter after one run with
``experimental_preserve_all_tensors``, so sparse (``DENSIFY``) and float16 (``DEQUANTIZE``)
constants come out exactly as TFLite computes with them. The graph is rewritten in ONNX's NCHW
layout, with the TFLite input and output layout (NHWC, same names and shapes) at its boundary and a
free batch dimension. The landmark network's segmentation head, unused here, is dropped unless
``--keep-segmentation``. The script then runs both on random inputs and reports the largest
difference of each output; the conversion is deterministic (the same sha256 each run). Its output
on the 0.10.21 wheel::

    pose_detection: ... (sha256 9ba9dd3d42efaaba) -> .../pose_detection.onnx (sha256 8d7afa8337319f01), 248 nodes
      output Identity: max |tflite - onnx| = 0.000429
      output Identity_1: max |tflite - onnx| = 0.000404
    pose_landmark_full: ... (sha256 e9a5c5cb17f736fa) -> .../pose_landmark_full.onnx (sha256 4cef5013712231a4), 318 nodes
      output Identity: max |tflite - onnx| = 0.00446
      output Identity_1: max |tflite - onnx| = 1.76e-08
      output Identity_3: max |tflite - onnx| = 0.000275
      output Identity_4: max |tflite - onnx| = 2.96e-05

(on real frames the tests compare with mediapipe itself: ``tests/pose/test_blazepose.py``).
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path

import numpy as np

MODELS = {
    "pose_detection": "pose_detection/pose_detection.tflite",
    "pose_landmark_full": "pose_landmark/pose_landmark_full.tflite",
}

ACT_NONE, ACT_RELU, ACT_RELU_N1_TO_1, ACT_RELU6, ACT_TANH = 0, 1, 2, 3, 4
PAD_SAME, PAD_VALID = 0, 1
NHWC_TO_NCHW = [0, 3, 1, 2]
NCHW_TO_NHWC = [0, 2, 3, 1]


def _opt(op, cls):
    import tflite  # noqa: PLC0415

    o = getattr(tflite, cls)()
    bo = op.BuiltinOptions()
    o.Init(bo.Bytes, bo.Pos)
    return o


def _same_pads(in_size: int, k: int, stride: int, dil: int) -> tuple[int, int]:
    out = -(-in_size // stride)
    total = max((out - 1) * stride + (k - 1) * dil + 1 - in_size, 0)
    return total // 2, total - total // 2


class Converter:
    def __init__(self, path: Path) -> None:
        import tflite  # noqa: PLC0415
        from ai_edge_litert.interpreter import Interpreter, OpResolverType  # noqa: PLC0415

        self.tfl = tflite
        self.buf = path.read_bytes()
        self.model = tflite.Model.GetRootAsModel(self.buf, 0)
        self.g = self.model.Subgraphs(0)
        # without XNNPACK: the delegate would fold the constants away and leave their tensors empty
        self.interp = Interpreter(
            model_path=str(path),
            experimental_preserve_all_tensors=True,
            experimental_op_resolver_type=OpResolverType.BUILTIN_WITHOUT_DEFAULT_DELEGATES,
        )
        self.interp.allocate_tensors()
        inp = self.interp.get_input_details()[0]
        self.interp.set_tensor(inp["index"], np.zeros(inp["shape"], dtype=np.float32))
        self.interp.invoke()
        self.nodes: list = []
        self.inits: dict[str, np.ndarray] = {}
        self.layout: dict[int, str] = {}  # tensor index -> "nchw" (4D activations) or "plain"
        self.const: set[int] = set()
        self._n = 0

    # -- helpers -----------------------------------------------------------------------------
    def tname(self, i: int) -> str:
        return f"t{i}_" + self.g.Tensors(i).Name().decode().replace("/", "_").replace(";", "_")[:60]

    def shape(self, i: int) -> list[int]:
        t = self.g.Tensors(i)
        return t.ShapeAsNumpy().tolist() if t.ShapeLength() else []

    def value(self, i: int) -> np.ndarray:
        return np.array(self.interp.get_tensor(i))

    def fresh(self, base: str) -> str:
        self._n += 1
        return f"{base}__{self._n}"

    def init(self, name: str, arr: np.ndarray) -> str:
        """A constant; float32 weights that are exactly float16 values (as TFLite stores them) are
        kept as float16 behind a Cast, which halves the file and changes no value."""
        if (
            arr.dtype == np.float32
            and arr.size >= 256
            and np.array_equal(arr.astype(np.float16).astype(np.float32), arr)
        ):
            self.inits[name + "_f16"] = arr.astype(np.float16)
            self.node("Cast", [name + "_f16"], [name], to=1)  # 1 = FLOAT
            return name
        self.inits[name] = arr
        return name

    def node(self, op: str, inputs: list[str], outputs: list[str], **attrs) -> None:
        from onnx import helper  # noqa: PLC0415

        self.nodes.append(helper.make_node(op, inputs, outputs, name=self.fresh(op), **attrs))

    def activation(self, src: str, dst: str, act: int) -> None:
        if act == ACT_NONE:
            self.node("Identity", [src], [dst])
        elif act == ACT_RELU:
            self.node("Relu", [src], [dst])
        elif act == ACT_RELU6:
            lo = self.init(self.fresh("zero"), np.array(0.0, dtype=np.float32))
            hi = self.init(self.fresh("six"), np.array(6.0, dtype=np.float32))
            self.node("Clip", [src, lo, hi], [dst])
        elif act == ACT_RELU_N1_TO_1:
            lo = self.init(self.fresh("m1"), np.array(-1.0, dtype=np.float32))
            hi = self.init(self.fresh("p1"), np.array(1.0, dtype=np.float32))
            self.node("Clip", [src, lo, hi], [dst])
        elif act == ACT_TANH:
            self.node("Tanh", [src], [dst])
        else:
            raise NotImplementedError(f"fused activation {act}")

    def emit(self, op: str, inputs: list[str], out_idx: int, act: int, **attrs) -> None:
        """One ONNX node for a TFLite op, then its fused activation (if any) into the tensor's name."""
        if act == ACT_NONE:
            self.node(op, inputs, [self.tname(out_idx)], **attrs)
            return
        raw = self.fresh(self.tname(out_idx) + "_pre")
        self.node(op, inputs, [raw], **attrs)
        self.activation(raw, self.tname(out_idx), act)

    def as_nchw(self, i: int) -> str:
        if self.layout.get(i) == "nchw" or len(self.shape(i)) != 4:
            return self.tname(i)
        out = self.fresh(self.tname(i) + "_nchw")
        self.node("Transpose", [self.tname(i)], [out], perm=NHWC_TO_NCHW)
        return out

    def as_nhwc(self, i: int) -> str:
        if self.layout.get(i) != "nchw":
            return self.tname(i)
        out = self.fresh(self.tname(i) + "_nhwc")
        self.node("Transpose", [self.tname(i)], [out], perm=NCHW_TO_NHWC)
        return out

    # -- conversion --------------------------------------------------------------------------
    def convert(self, graph_name: str):
        from onnx import TensorProto, helper, numpy_helper  # noqa: PLC0415

        tfl = self.tfl
        g = self.g
        inputs = g.InputsAsNumpy().tolist()
        outputs = g.OutputsAsNumpy().tolist()
        onnx_inputs = []
        for i in inputs:
            shp = self.shape(i)
            name = g.Tensors(i).Name().decode()
            onnx_inputs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, ["batch", *shp[1:]]))
            self.node("Transpose", [name], [self.tname(i)], perm=NHWC_TO_NCHW)
            self.layout[i] = "nchw"
        for k in range(g.OperatorsLength()):
            op = g.Operators(k)
            oc = self.model.OperatorCodes(op.OpcodeIndex())
            opname = tfl.opcode2name(max(oc.BuiltinCode(), oc.DeprecatedBuiltinCode()))
            ins = op.InputsAsNumpy().tolist()
            outs = op.OutputsAsNumpy().tolist()
            o = outs[0]
            if opname in ("DEQUANTIZE", "DENSIFY"):
                self.const.add(o)
                continue
            if opname in ("CONV_2D", "DEPTHWISE_CONV_2D"):
                x, w = ins[0], ins[1]
                b = ins[2] if len(ins) > 2 and ins[2] >= 0 else None
                wv = self.value(w).astype(np.float32)  # (O, kh, kw, I) or (1, kh, kw, C*m)
                if opname == "CONV_2D":
                    opts = _opt(op, "Conv2DOptions")
                    wt = wv.transpose(0, 3, 1, 2)
                    group = 1
                else:
                    opts = _opt(op, "DepthwiseConv2DOptions")
                    cin = self.shape(x)[3]
                    wt = wv.transpose(3, 0, 1, 2)  # (C*m, 1, kh, kw)
                    group = cin
                kh, kw = wt.shape[2], wt.shape[3]
                sh, sw = opts.StrideH(), opts.StrideW()
                dh, dw = opts.DilationHFactor(), opts.DilationWFactor()
                _, ih, iw, _ = self.shape(x)
                if opts.Padding() == PAD_SAME:
                    pt, pb = _same_pads(ih, kh, sh, dh)
                    pl, pr = _same_pads(iw, kw, sw, dw)
                else:
                    pt = pb = pl = pr = 0
                wn = self.init(self.fresh(self.tname(w)), wt)
                args = [self.as_nchw(x), wn]
                if b is not None:
                    args.append(self.init(self.fresh(self.tname(b)), self.value(b).astype(np.float32)))
                self.emit(
                    "Conv",
                    args,
                    o,
                    opts.FusedActivationFunction(),
                    kernel_shape=[kh, kw],
                    strides=[sh, sw],
                    dilations=[dh, dw],
                    pads=[pt, pl, pb, pr],
                    group=group,
                )
                self.layout[o] = "nchw"
            elif opname == "ADD":
                opts = _opt(op, "AddOptions")
                args = []
                for i in ins:
                    if (
                        i in self.const
                        or g.Tensors(i).Buffer()
                        and self.model.Buffers(g.Tensors(i).Buffer()).DataLength()
                    ):
                        v = self.value(i).astype(np.float32)
                        if v.ndim == 4 or (v.ndim == 1 and len(self.shape(o)) == 4):
                            v = v.reshape(1, -1, 1, 1) if v.ndim == 1 else v.transpose(NHWC_TO_NCHW)
                        args.append(self.init(self.fresh(self.tname(i)), v))
                    else:
                        args.append(self.as_nchw(i) if len(self.shape(o)) == 4 else self.tname(i))
                self.emit("Add", args, o, opts.FusedActivationFunction())
                self.layout[o] = "nchw" if len(self.shape(o)) == 4 else "plain"
            elif opname == "PAD":
                pads = self.value(ins[1]).astype(np.int64)  # (4, 2) NHWC
                order = NHWC_TO_NCHW
                onnx_pads = [int(pads[d, 0]) for d in order] + [int(pads[d, 1]) for d in order]
                pn = self.init(self.fresh("pads"), np.array(onnx_pads, dtype=np.int64))
                self.node("Pad", [self.as_nchw(ins[0]), pn], [self.tname(o)], mode="constant")
                self.layout[o] = "nchw"
            elif opname == "MAX_POOL_2D":
                opts = _opt(op, "Pool2DOptions")
                kh, kw = opts.FilterHeight(), opts.FilterWidth()
                sh, sw = opts.StrideH(), opts.StrideW()
                _, ih, iw, _ = self.shape(ins[0])
                if opts.Padding() == PAD_SAME:
                    pt, pb = _same_pads(ih, kh, sh, 1)
                    pl, pr = _same_pads(iw, kw, sw, 1)
                else:
                    pt = pb = pl = pr = 0
                self.emit(
                    "MaxPool",
                    [self.as_nchw(ins[0])],
                    o,
                    opts.FusedActivationFunction(),
                    kernel_shape=[kh, kw],
                    strides=[sh, sw],
                    pads=[pt, pl, pb, pr],
                )
                self.layout[o] = "nchw"
            elif opname == "RESHAPE":
                target = self.shape(o)
                shp = [0] + [int(d) for d in target[1:]]  # keep the batch dimension free
                sn = self.init(self.fresh("shape"), np.array(shp, dtype=np.int64))
                if len(target) == 4:
                    tmp = self.fresh(self.tname(o) + "_nhwc")
                    self.node("Reshape", [self.as_nhwc(ins[0]), sn], [tmp])
                    self.node("Transpose", [tmp], [self.tname(o)], perm=NHWC_TO_NCHW)
                    self.layout[o] = "nchw"
                else:
                    self.node("Reshape", [self.as_nhwc(ins[0]), sn], [self.tname(o)])
                    self.layout[o] = "plain"
            elif opname == "CONCATENATION":
                opts = _opt(op, "ConcatenationOptions")
                axis = opts.Axis()
                nd = len(self.shape(o))
                axis = axis % nd
                if nd == 4:
                    axis = NHWC_TO_NCHW.index(axis)
                    args = [self.as_nchw(i) for i in ins]
                    self.layout[o] = "nchw"
                else:
                    args = [self.as_nhwc(i) for i in ins]
                    self.layout[o] = "plain"
                self.emit("Concat", args, o, opts.FusedActivationFunction(), axis=axis)
            elif opname == "DEPTH_TO_SPACE":
                opts = _opt(op, "DepthToSpaceOptions")
                self.node(
                    "DepthToSpace", [self.as_nchw(ins[0])], [self.tname(o)], blocksize=opts.BlockSize(), mode="DCR"
                )
                self.layout[o] = "nchw"
            elif opname == "RESIZE_BILINEAR":
                opts = _opt(op, "ResizeBilinearOptions")
                _, ih, iw, _ = self.shape(ins[0])
                _, oh, ow, _ = self.shape(o)
                if opts.AlignCorners():
                    mode = "align_corners"
                elif opts.HalfPixelCenters():
                    mode = "half_pixel"
                else:
                    mode = "asymmetric"
                assert oh % ih == 0 and ow % iw == 0, (ih, oh, iw, ow)
                scales = self.init(self.fresh("scales"), np.array([1, 1, oh / ih, ow / iw], dtype=np.float32))
                roi = self.init(self.fresh("roi"), np.zeros(0, dtype=np.float32))
                self.node(
                    "Resize",
                    [self.as_nchw(ins[0]), roi, scales],
                    [self.tname(o)],
                    mode="linear",
                    coordinate_transformation_mode=mode,
                )
                self.layout[o] = "nchw"
            elif opname == "LOGISTIC":
                nd = len(self.shape(o))
                self.node("Sigmoid", [self.as_nchw(ins[0]) if nd == 4 else self.as_nhwc(ins[0])], [self.tname(o)])
                self.layout[o] = "nchw" if nd == 4 else "plain"
            else:
                raise NotImplementedError(f"TFLite op {opname}")
        onnx_outputs = []
        for i in outputs:
            name = g.Tensors(i).Name().decode()
            shp = self.shape(i)
            if self.layout.get(i) == "nchw":
                self.node("Transpose", [self.tname(i)], [name], perm=NCHW_TO_NHWC)
            else:
                self.node("Identity", [self.tname(i)], [name])
            onnx_outputs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, ["batch", *shp[1:]]))
        graph = helper.make_graph(
            self.nodes,
            graph_name,
            onnx_inputs,
            onnx_outputs,
            initializer=[numpy_helper.from_array(v, k) for k, v in self.inits.items()],
        )
        model = helper.make_model(
            graph, producer_name="mocanet-anim tools/convert_blazepose.py", opset_imports=[helper.make_opsetid("", 13)]
        )
        model.ir_version = 8
        return model


def drop_outputs(model, drop):
    """The model without the outputs ``drop(output)`` selects, and the nodes only they needed."""
    import onnx  # noqa: PLC0415

    keep = [o.name for o in model.graph.output if not drop(o)]
    ex = onnx.utils.Extractor(model)
    out = ex.extract_model([i.name for i in model.graph.input], keep)
    out.producer_name = model.producer_name
    del out.opset_import[:]
    out.opset_import.extend(model.opset_import)
    out.ir_version = model.ir_version
    return out


def compare(tflite_path: Path, onnx_path: Path, seed: int = 0, runs: int = 3) -> dict[str, float]:
    """Largest absolute difference of each output, TFLite vs ONNX, on random inputs in the model's range."""
    import onnxruntime as ort  # noqa: PLC0415
    from ai_edge_litert.interpreter import Interpreter  # noqa: PLC0415

    it = Interpreter(model_path=str(tflite_path))
    it.allocate_tensors()
    inp = it.get_input_details()[0]
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(seed)
    worst: dict[str, float] = {}
    lo = -1.0 if "detection" in tflite_path.name else 0.0
    for _ in range(runs):
        x = rng.uniform(lo, 1.0, size=inp["shape"]).astype(np.float32)
        it.set_tensor(inp["index"], x)
        it.invoke()
        ref = {d["name"]: it.get_tensor(d["index"]) for d in it.get_output_details()}
        got = dict(zip([o.name for o in sess.get_outputs()], sess.run(None, {sess.get_inputs()[0].name: x})))
        for k, v in ref.items():
            if k in got:  # (the landmark model's segmentation output is dropped)
                worst[k] = max(worst.get(k, 0.0), float(np.abs(v - got[k]).max()))
    return worst


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tflite-dir", type=Path, required=True, help="mediapipe/modules of a mediapipe 0.10.21 install")
    ap.add_argument("--out", type=Path, required=True, help="folder for the .onnx files")
    ap.add_argument(
        "--keep-segmentation",
        action="store_true",
        help="keep the landmark model's person-segmentation head (unused here; dropping it saves ~30%% of its time)",
    )
    args = ap.parse_args(argv)
    import onnx  # noqa: PLC0415

    args.out.mkdir(parents=True, exist_ok=True)
    for name, rel in MODELS.items():
        src = args.tflite_dir / rel
        conv = Converter(src)
        model = conv.convert(name)
        onnx.checker.check_model(model)
        if name == "pose_landmark_full" and not args.keep_segmentation:
            model = drop_outputs(
                model, lambda o: [d.dim_value for d in o.type.tensor_type.shape.dim[1:]] == [256, 256, 1]
            )
            onnx.checker.check_model(model)
        dst = args.out / f"{name}.onnx"
        onnx.save(model, str(dst))
        diffs = compare(src, dst)
        sha_in = hashlib.sha256(src.read_bytes()).hexdigest()[:16]
        sha_out = hashlib.sha256(dst.read_bytes()).hexdigest()[:16]
        print(f"{name}: {src} (sha256 {sha_in}) -> {dst} (sha256 {sha_out}), {len(model.graph.node)} nodes")
        for k, v in diffs.items():
            print(f"  output {k}: max |tflite - onnx| = {v:.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
