"""``r4dyn export CHECKPOINT --format onnx --out depth.onnx``: the depth network as an ONNX graph for deployment.

The graph takes ``image`` (B, 3, H, W) float32 RGB in [0, 1] at the checkpoint's network size (and, for radar-input
presets, ``radar_image`` (B, 1, H, W) float32 metres, 0 = no point, as :func:`r4dyn.radar.radar_input_depth`
makes it) and returns ``depth`` (B, 1, H, W) float32 metres: the sigmoid disparity through the config's
``min_depth`` / ``max_depth``, what ``r4dyn predict`` computes at the network size. Batch is dynamic.

Why a copy of the network is rewritten first, and the graph checked: with this torch build's TorchScript exporter
the decoder's reflection-padded convolutions (``padding_mode="reflect"``) came out wrong in some processes (the
exported disparity up to 0.04 off torch's; exports of the same network in one process depended on what was
exported before). Each such convolution becomes an explicit reflection pad and an unpadded convolution with the
same weights (the same computation in torch, asserted on export), and the written graph is run with ONNX Runtime
on the export's inputs and compared with torch's depth: more than 1e-4 m apart, the export fails instead of
writing a wrong file (``onnxruntime`` is in the ``onnx`` extra; without it the check is skipped and said so).
"""

from __future__ import annotations

import copy
import io
import sys
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from r4dyn.models import disp_to_depth
from r4dyn.predict import load_depth_model
from simradar.errors import UserError
from simradar.io.atomic import atomic_write_bytes

__all__ = ["OPSET", "TOLERANCE_M", "check_graph", "explicit_padding", "export_onnx"]

OPSET = 17
_PADS = {"reflect": nn.ReflectionPad2d, "replicate": nn.ReplicationPad2d}


def explicit_padding(module: nn.Module) -> nn.Module:
    """``module`` (in place) with every ``Conv2d`` of a non-zero padding mode replaced by that pad and an unpadded
    ``Conv2d`` holding the same weights."""
    for name, child in list(module.named_children()):
        if isinstance(child, nn.Conv2d) and child.padding_mode in _PADS:
            conv = nn.Conv2d(child.in_channels, child.out_channels, child.kernel_size, child.stride, 0,
                             child.dilation, child.groups, child.bias is not None)
            conv.load_state_dict(child.state_dict())
            ph, pw = child.padding  # the pad layers take (left, right, top, bottom)
            setattr(module, name, nn.Sequential(_PADS[child.padding_mode]((pw, pw, ph, ph)), conv))
        else:
            explicit_padding(child)
    return module


class _DepthGraph(nn.Module):
    """image (and radar image) -> depth in metres, as the graph exports it."""

    def __init__(self, net: nn.Module, min_depth: float, max_depth: float, radar: bool) -> None:
        super().__init__()
        self.net, self.min_depth, self.max_depth, self.radar = net, min_depth, max_depth, radar

    def forward(self, image: torch.Tensor, radar_image: torch.Tensor | None = None) -> torch.Tensor:
        disp = self.net(image, radar_image if self.radar else None)[("disp", 0)]
        return disp_to_depth(disp, self.min_depth, self.max_depth)[1]


def export_onnx(checkpoint: str | Path, out: str | Path) -> Path:
    """Write the depth network of ``checkpoint`` as ONNX to ``out`` (atomically); returns ``out``."""
    out = Path(out)
    net, cfg = load_depth_model(checkpoint)
    radar = bool(cfg.data.radar_input)
    plain = _DepthGraph(net, cfg.model.min_depth, cfg.model.max_depth, radar).eval()
    graph = _DepthGraph(explicit_padding(copy.deepcopy(net)), cfg.model.min_depth, cfg.model.max_depth,
                        radar).eval()
    w, h = cfg.data.size_wh
    gen = torch.Generator().manual_seed(0)
    inputs = (torch.rand(1, 3, h, w, generator=gen),) + ((torch.rand(1, 1, h, w, generator=gen) * 50.0,)
                                                         if radar else ())
    with torch.no_grad():
        want = plain(*inputs)
        if not torch.equal(want, graph(*inputs)):  # the rewrite must not change the computation
            raise RuntimeError("explicit padding changed the depth network's output")
    want = want.numpy()
    names = ["image", "radar_image"][:len(inputs)]
    buf = io.BytesIO()
    try:
        with warnings.catch_warnings():  # the tracer's notes on shape checks: the graph is for this size's batch
            warnings.simplefilter("ignore")
            torch.onnx.export(graph, inputs, buf, input_names=names, output_names=["depth"], opset_version=OPSET,
                              dynamic_axes={n: {0: "batch"} for n in [*names, "depth"]}, dynamo=False)
    except ModuleNotFoundError as exc:
        raise UserError(f"--format onnx needs the onnx package ({exc}): pip install 'r4dyn-toolkit[onnx]'") from None
    check_graph(buf.getvalue(), dict(zip(names, (t.numpy() for t in inputs), strict=True)), want)
    atomic_write_bytes(out, buf.getvalue())
    return out


#: How far ONNX Runtime's depth may be from torch's (metres).
TOLERANCE_M = 1e-4


def check_graph(graph: bytes, feeds: dict, want_depth) -> bool:
    """Run the exported ``graph`` with ONNX Runtime on ``feeds`` and compare with torch's ``want_depth``;
    RuntimeError beyond :data:`TOLERANCE_M`. False (and a line on stderr) when onnxruntime is not installed."""
    try:  # optional (the onnx extra)
        import onnxruntime as ort
    except ImportError:
        print("r4dyn export: onnxruntime not installed: the graph is not checked against torch "
              "(pip install 'r4dyn-toolkit[onnx]')", file=sys.stderr)
        return False
    got = ort.InferenceSession(graph).run(["depth"], feeds)[0]
    err = float(np.abs(got - want_depth).max())
    if not err <= TOLERANCE_M:
        raise RuntimeError(f"the exported graph's depth is {err:.3g} m off torch's (tolerance {TOLERANCE_M:g} m): "
                           "not written")
    return True
