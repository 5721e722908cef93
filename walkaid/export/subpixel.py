"""ConvTranspose2d(k4, s2, p1) rewritten exactly as one Conv2d and a phase interleave.

Quantized ConvTranspose2d gives wrong results on this CPU's default engines (x86, onednn)
whenever in_channels != out_channels, and fbgemm's is slower than fp32. Plain Conv2d is
correct and fast everywhere, so the generator's upsampling is re-expressed with it.

Sub-pixel decomposition: output row ``o = 2m + a`` of ConvTranspose2d(k=4, s=2, p=1) sees
input rows ``m + a - 1`` and ``m + a`` through kernel rows ``3 - a`` and ``1 - a`` (a = 0, 1).
So one Conv2d(c_in, 4 c_out, k=2, padding=1) computes all four phases (a, b) on an
(H+1) x (W+1) grid; phase (a, b) is its window starting at (a, b), and PixelShuffle(2)
interleaves the phases (done directly in channels-last order). That costs (H+1)(W+1)/HW of the deconvolution's multiply-adds
(1.27x at 8x8, 1.03x at 64x64), against 2.25x for a zero-padded 3x3 kernel.
"""

from __future__ import annotations

import torch
from torch import nn


class PhaseInterleave(nn.Module):
    """(B, 4C, H+1, W+1) phase-major conv output -> (B, C, 2H, 2W). Works on quantized tensors.

    Works in channels-last order (what quantized Conv2d produces and consumes), so neither this
    nor the next convolution has to transpose the activations: each phase is one strided copy
    into its rows and columns of the output, quantized bytes moved as they are.
    """

    def forward(self, y: torch.Tensor) -> torch.Tensor:
        b, c4, h1, w1 = y.shape
        c, h, w = c4 // 4, h1 - 1, w1 - 1
        t = y.permute(0, 2, 3, 1)  # (B, H+1, W+1, 4C); phase (a, b) in channels [(2a+b) C, (2a+b+1) C)
        if y.is_quantized:
            out = torch._empty_affine_quantized([b, h, 2, w, 2, c], scale=y.q_scale(), zero_point=y.q_zero_point(), dtype=y.dtype)
        else:
            out = torch.empty([b, h, 2, w, 2, c], dtype=y.dtype)
        for row in (0, 1):
            for col in (0, 1):
                phase = 2 * row + col
                out[:, :, row, :, col, :] = t[:, row : row + h, col : col + w, phase * c : (phase + 1) * c]
        return out.reshape(b, 2 * h, 2 * w, c).permute(0, 3, 1, 2)  # (B, C, 2H, 2W), channels-last in memory


def subpixel_conv(deconv: nn.ConvTranspose2d) -> nn.Conv2d:
    """The Conv2d(c_in, 4 c_out, k=2, p=1) whose output, through PhaseInterleave, equals ``deconv``.

    Output channel ``(2a + b) c_out + oc`` holds phase (a, b) of deconvolution channel ``oc``.
    """
    if (
        deconv.kernel_size != (4, 4)
        or deconv.stride != (2, 2)
        or deconv.padding != (1, 1)
        or deconv.output_padding != (0, 0)
        or deconv.dilation != (1, 1)
        or deconv.groups != 1
    ):
        raise ValueError(f"only ConvTranspose2d(k=4, s=2, p=1) is supported, got {deconv}")
    w = deconv.weight.detach()  # (c_in, c_out, 4, 4)
    c_in, c_out = w.shape[:2]
    conv = nn.Conv2d(c_in, 4 * c_out, 2, 1, 1, bias=deconv.bias is not None)
    kernel = torch.empty(2, 2, c_out, c_in, 2, 2, dtype=w.dtype)  # (a, b, oc, ic, t, u)
    for a in (0, 1):
        for b in (0, 1):
            for t in (0, 1):
                for u in (0, 1):
                    kernel[a, b, :, :, t, u] = w[:, :, 3 - a - 2 * t, 3 - b - 2 * u].t()
    with torch.no_grad():
        conv.weight.copy_(kernel.reshape(4 * c_out, c_in, 2, 2))
        if deconv.bias is not None:
            conv.bias.copy_(deconv.bias.detach().repeat(4))
    return conv
