"""int8 post-training static quantization of a StepModel (torchvision's recipe, beside the float model).

Fuse, prepare, calibrate, convert, correct biases, after checking the engine is supported:

- the convolution stacks (InvGen, Gen, Dis) and the latent Linears (InvGen's ``to_latent``,
  Gen's ``project``) are quantized statically: int8 weights per output channel, activations
  calibrated on train frames, half of them positives (``frames`` says why);
- the Gen's ConvTranspose2d layers are already sub-pixel Conv2d here (``graph``), so every
  layer runs on the fast and correct x86 Conv2d kernels;
- activations use the full 8-bit range where the engine computes it exactly (CPUs with VNNI;
  ``walkaid.modelfile.full_range_exact`` probes it), else the engine default 7-bit range,
  which cannot overflow the int16 sums of older CPUs. On the trained 64 px model the 8-bit
  range halves the feature error (phi_D rms 0.109 -> 0.054);
- empirical bias correction (Nagel et al., "Data-Free Quantization", 2019): rounding biases
  every layer's output the same way on every frame, and the head reads those biases as
  evidence. After conversion each int8 layer's mean output error per channel, measured on the
  calibration frames against the float model, is subtracted from its bias, layer by layer in
  graph order (twice, since correcting one layer changes what the next one sees), and then
  the float reduce Linears of the head, whose inputs are the int8 features (on the trained
  64 px model: max |dp| on 2700 val frames 0.438 -> 0.132 with the 8-bit range; with the 7-bit
  range the correction does not help, its error is mostly not bias: `walkaid export-study`);
- the head (reduce Linears, LSTM, last Linear) stays fp32: phi_R, phi_D, phi_F feed p directly,
  and measured at 128 px, w = 64, one thread, the fp32 reduce Linears (0.06-0.16 ms each) were
  faster than dynamic int8 ones (0.14-0.25 ms), which must quantize their inputs per frame.
"""

from __future__ import annotations

import copy
import logging
import warnings
from collections.abc import Iterable

import torch
from torch import nn
from torch.ao.quantization import HistogramObserver, QConfig, convert, fuse_modules, get_default_qconfig, prepare

from walkaid.errors import UserError
from walkaid.export.graph import StepModel
from walkaid.modelfile import full_range_exact

log = logging.getLogger(__name__)

DEFAULT_ENGINE = "x86"
GENERATOR_PARTS = ("quant_image", "invgen_down", "to_latent", "project", "gen_up", "dequant_generated")
DISCRIMINATOR_PARTS = ("quant_pair", "dis_down", "dequant_features")


def check_engine(engine: str) -> None:
    """Raise UserError unless this torch build can run quantized kernels on ``engine``."""
    supported = torch.backends.quantized.supported_engines
    if engine not in supported or engine == "none":
        raise UserError(f"quantized engine {engine!r} is not supported by this torch build (supported: {', '.join(e for e in supported if e != 'none')})")


def quiet_quantization_warnings() -> None:
    """torch 2.13 warns on every quantized-tensor creation that the API is deprecated; say it once in the docs, not per frame."""
    warnings.filterwarnings("ignore", message=r".*quantize_per_tensor.*deprecated.*")
    warnings.filterwarnings("ignore", message=r".*torch\.ao\.quantization.*deprecated.*")
    warnings.filterwarnings("ignore", message=r".*reduce_range will be deprecated.*")
    warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"torch\.(ao\.quantization|jit).*")


def _fuse(model: StepModel) -> None:
    """Conv2d + ReLU of each generator stage, and Gen's project Linear + ReLU."""
    for stage in model.gen_up:
        if isinstance(stage.relu, nn.ReLU):
            fuse_modules(stage, [["conv", "relu"]], inplace=True)
    fuse_modules(model.project, [["0", "1"]], inplace=True)


def activation_bits(engine: str) -> int:
    """8 where ``engine`` computes full-range uint8 activations exactly on this CPU, else 7."""
    return 8 if full_range_exact(engine) else 7


def _qconfig(engine: str, bits: int) -> QConfig:
    default = get_default_qconfig(engine)
    if bits == 7:
        return default
    return QConfig(activation=HistogramObserver.with_args(reduce_range=False), weight=default.weight)


def quantize_step_model(
    float_model: StepModel,
    calibration: Iterable[torch.Tensor],
    engine: str = DEFAULT_ENGINE,
    bits: int = 7,
    bias_correction_passes: int = 2,
    float_discriminator: bool = False,
) -> StepModel:
    """An int8 copy of ``float_model`` calibrated on ``calibration`` frames (each (1, n, S, S) in [-1, 1]).

    Frames are fed in order through ``step`` with the LSTM state carried, as at run time.
    ``bits`` is the activation range: 8 only where ``activation_bits(engine)`` says it is exact.
    With ``float_discriminator`` only InvGen and Gen are quantized and the discriminator stays
    fp32 (``walkaid export-study`` scores both: most of the int8 error is the discriminator's).
    ``float_model`` is left untouched.
    """
    if bits not in (7, 8):
        raise ValueError(f"activation bits must be 7 or 8, got {bits}")
    check_engine(engine)
    quiet_quantization_warnings()
    torch.backends.quantized.engine = engine
    frames = list(calibration)
    if not frames:
        raise UserError("no calibration frames: int8 quantization needs at least one")
    model = copy.deepcopy(float_model).eval()
    _fuse(model)
    qconfig = _qconfig(engine, bits)
    for name in GENERATOR_PARTS + (() if float_discriminator else DISCRIMINATOR_PARTS):
        getattr(model, name).qconfig = qconfig
    prepare(model, inplace=True)
    with torch.no_grad():
        h, c = model.initial_state()
        for frame in frames:
            _, h, c, _, _ = model.step(frame, h, c)
    convert(model, inplace=True)
    model.eval()
    for _ in range(bias_correction_passes):
        correct_biases(float_model, model, torch.cat(frames))
    log.info("calibrated int8 activations (%d bits) on %d frames (engine %s), %d bias-correction passes",
             bits, len(frames), engine, bias_correction_passes)  # fmt: skip
    return model


def _channel_means(model: StepModel, names: list[str], frames: torch.Tensor, batch: int = 32) -> dict[str, torch.Tensor]:
    """Mean output per channel (C,) of each named module over ``frames``, the model run on its own path."""
    totals: dict[str, torch.Tensor] = {name: torch.zeros(()) for name in names}
    counts = dict.fromkeys(names, 0)  # output rows seen: the Dis runs on (I, I') as a batch of two per frame
    modules = dict(model.named_modules())

    def recorder(name: str):
        def record(_module, _inputs, out: torch.Tensor) -> None:
            out = out.dequantize() if out.is_quantized else out
            totals[name] = totals[name] + out.mean(dim=[d for d in range(out.dim()) if d != 1]) * out.shape[0]
            counts[name] += out.shape[0]

        return record

    handles = [modules[name].register_forward_hook(recorder(name)) for name in names]
    try:
        with torch.no_grad():
            for chunk in frames.split(batch):
                model.features(chunk)
    finally:
        for handle in handles:
            handle.remove()
    return {name: totals[name] / counts[name] for name in names}


def correct_biases(float_model: StepModel, quantized: StepModel, frames: torch.Tensor) -> None:
    """One pass of empirical bias correction of ``quantized``, layer by layer in graph order.

    See the module docstring; ``frames`` (N, n, S, S) are the calibration frames. The float
    model is compared fused as ``quantized`` was, so module names and outputs match.
    """
    fused_float = copy.deepcopy(float_model).eval()
    _fuse(fused_float)
    float_modules = dict(fused_float.named_modules())
    layers = [(name, m) for name, m in quantized.named_modules() if hasattr(m, "set_weight_bias") and name in float_modules]
    expected = _channel_means(fused_float, [name for name, _ in layers], frames)
    for name, module in layers:  # in graph order: each correction changes what the next layer sees
        error = _channel_means(quantized, [name], frames)[name] - expected[name]
        bias = module.bias()
        module.set_weight_bias(module.weight(), (torch.zeros_like(error) if bias is None else bias) - error)
    _correct_head_inputs(fused_float, quantized, frames)


def _head_inputs(model: StepModel, frames: torch.Tensor, batch: int = 32) -> torch.Tensor:
    """What the head's reduce Linears output for ``frames``: (N, 10k)."""
    with torch.no_grad():
        return torch.cat([model.embed(*model.features(chunk)[:3]) for chunk in frames.split(batch)])


def _correct_head_inputs(fused_float: StepModel, quantized: StepModel, frames: torch.Tensor) -> None:
    """The head's reduce Linears (float) see int8 features: subtract their mean output error too."""
    error = (_head_inputs(quantized, frames) - _head_inputs(fused_float, frames)).mean(0)  # (10k,)
    with torch.no_grad():
        for linear, part in zip(quantized.reduce, error.split([lin.out_features for lin in quantized.reduce])):
            linear.bias -= part
