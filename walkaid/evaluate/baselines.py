"""The paper's baselines, built from the same networks as GONet so the comparison is fair.

- :class:`SupervisedCNN`: the discriminator's architecture (``Dis``: the conv stack, then one
  logit) trained from scratch on the labelled frames with BCE: "a CNN of the same size,
  without the GAN".
- :class:`Autoencoder`: InvGen's encoder + Gen's decoder, trained from scratch with an L2
  loss on traversable frames only; its reconstruction error, thresholded on validation,
  is the score.
- :func:`latent_search`: AnoGAN-style inversion, z optimised by back-propagation through the
  trained Gen for K steps (from InvGen's z or at random); the final loss is the score.
- :class:`DisparityNet` (stereo): an OpenCV StereoSGBM disparity map of the left / right
  images -> two fully connected layers.

:func:`fit` is the one small loop the baselines share (seeded batches from
``walkaid.train.loop.epoch_batches``, Adam, early stopping on a validation loss, a time box).
The GONet heads themselves are trained by ``walkaid.train`` (``fit_head``), never here.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np
import torch
from torch import nn

from walkaid.nets import Dis, GanConfig, Gen, InvGen, init_dcgan_weights
from walkaid.train.api import epoch_batches, to_float


def fit(model: nn.Module, batch_loss: Callable[[np.ndarray], torch.Tensor], n: int, *,
        val_loss: Callable[[], float], epochs: int, batch_size: int, lr: float, seed: int,
        patience: int = 10, max_s: float | None = None, beta1: float = 0.9) -> dict:
    """Train ``model`` on ``n`` items; keeps the weights of the best validation epoch.

    ``batch_loss(indices)`` is the mean loss of a batch (model in train mode); ``val_loss()``
    is called with the model in eval mode after every epoch. Stops after ``epochs``, after
    ``patience`` epochs without a better validation loss, or at the first epoch boundary after
    ``max_s`` seconds.
    """
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=lr, betas=(beta1, 0.999))
    best = {"val_loss": float("inf"), "epoch": -1, "state": {k: v.clone() for k, v in model.state_dict().items()}}
    started, stopped_by, epoch = time.monotonic(), "epochs", -1
    for epoch in range(epochs):
        model.train()
        for _, idx, _ in epoch_batches(n, batch_size, seed, epoch):
            loss = batch_loss(idx)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        model.eval()
        with torch.no_grad():
            current = float(val_loss())
        if current < best["val_loss"] - 1e-9:
            best = {"val_loss": current, "epoch": epoch, "state": {k: v.detach().clone() for k, v in model.state_dict().items()}}
        elif epoch - best["epoch"] >= patience:
            stopped_by = "patience"
            break
        if max_s is not None and time.monotonic() - started >= max_s:
            stopped_by = "time"
            break
    model.load_state_dict(best["state"])
    model.eval()
    return {"best_epoch": best["epoch"], "epochs_run": epoch + 1, "val_loss": best["val_loss"],
            "stopped_by": stopped_by, "train_s": round(time.monotonic() - started, 1)}


def batched(fn: Callable[[torch.Tensor], torch.Tensor], images_uint8: torch.Tensor, batch: int = 128) -> np.ndarray:
    """``fn`` over uint8 images (n, C, S, S) converted to [-1, 1], in batches, without gradients."""
    out = []
    with torch.no_grad():
        for s in range(0, len(images_uint8), batch):
            out.append(fn(to_float(images_uint8[s : s + batch])).detach().cpu())
    return torch.cat(out).numpy() if out else np.zeros(0, np.float32)


# --------------------------------------------------------------------------- supervised CNN


class SupervisedCNN(nn.Module):
    """The discriminator's architecture as a plain classifier: image -> traversable probability."""

    def __init__(self, cfg: GanConfig):
        super().__init__()
        self.cfg = cfg
        self.net = Dis(cfg)  # conv stack (B, 8w, b, b) -> one logit (B,)
        self.net.apply(init_dcgan_weights)

    def logit(self, image: torch.Tensor) -> torch.Tensor:
        return self.net(image)  # (B,)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.logit(image))  # (B,)


def train_cnn(cfg: GanConfig, images: torch.Tensor, labels: np.ndarray, val_images: torch.Tensor, val_labels: np.ndarray,
              *, seed: int, epochs: int = 100, batch_size: int = 64, lr: float = 2e-4, patience: int = 10,
              max_s: float | None = None) -> tuple[SupervisedCNN, dict]:
    """The supervised CNN on labelled uint8 images (n, C, S, S); BCE, early stopping on val BCE."""
    torch.manual_seed(seed)
    model = SupervisedCNN(cfg)
    y, val_y = torch.as_tensor(labels, dtype=torch.float32), torch.as_tensor(val_labels, dtype=torch.float32)
    bce = nn.BCEWithLogitsLoss()

    def val_loss() -> float:
        return float(bce(torch.from_numpy(batched(model.logit, val_images)), val_y))

    info = fit(model, lambda idx: bce(model.logit(to_float(images[idx])), y[idx]), len(images), val_loss=val_loss,
               epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, patience=patience, max_s=max_s, beta1=0.5)
    return model, info


# --------------------------------------------------------------------------- autoencoder


class Autoencoder(nn.Module):
    """InvGen's structure as the encoder, Gen's as the decoder, trained together from scratch."""

    def __init__(self, cfg: GanConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder, self.decoder = InvGen(cfg), Gen(cfg)
        self.apply(init_dcgan_weights)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.decoder(self.encoder(image))  # (B, n, S, S)


def squared_error(image: torch.Tensor, reconstruction: torch.Tensor) -> torch.Tensor:
    """Per-frame mean (I - I')^2, (B,)."""
    return (image - reconstruction).pow(2).flatten(1).mean(1)


def absolute_error(image: torch.Tensor, reconstruction: torch.Tensor) -> torch.Tensor:
    """Per-frame mean |I - I'|, (B,): phi_R averaged, GONet's residual as one number."""
    return (image - reconstruction).abs().flatten(1).mean(1)


def train_autoencoder(cfg: GanConfig, positives: torch.Tensor, val_positives: torch.Tensor, *, seed: int,
                      epochs: int = 100, batch_size: int = 64, lr: float = 2e-4, patience: int = 10,
                      max_s: float | None = None) -> tuple[Autoencoder, dict]:
    """The autoencoder on traversable uint8 images only, L2 loss, early stopping on val positives."""
    torch.manual_seed(seed)
    model = Autoencoder(cfg)

    def batch_loss(idx: np.ndarray) -> torch.Tensor:
        x = to_float(positives[idx])
        return squared_error(x, model(x)).mean()

    def val_loss() -> float:
        return float(batched(lambda x: squared_error(x, model(x)), val_positives).mean()) if len(val_positives) else 0.0

    info = fit(model, batch_loss, len(positives), val_loss=val_loss, epochs=epochs, batch_size=batch_size, lr=lr,
               seed=seed, patience=patience, max_s=max_s, beta1=0.5)
    return model, info


# --------------------------------------------------------------------------- latent search (AnoGAN)


def latent_search(gen: Gen, dis: Dis, images: torch.Tensor, z0: torch.Tensor, *, steps: int, lam: float = 0.1,
                  lr: float = 0.05) -> tuple[torch.Tensor, torch.Tensor]:
    """Optimise z for ``steps`` Adam steps so Gen(z) matches float images (B, n, S, S).

    Loss per frame (InvGen's): (1 - lam) mean|I - Gen(z)| + lam mean|f(I) - f(Gen(z))|.
    Gen and Dis stay frozen (eval mode). Returns the final per-frame loss (B,) and z.
    """
    gen.eval()
    dis.eval()
    z = z0.detach().clone().requires_grad_(True)
    opt = torch.optim.Adam([z], lr=lr)
    with torch.no_grad():
        f_real = dis.features(images)

    def loss_per_frame() -> torch.Tensor:
        generated = gen(z)
        pixel = (images - generated).abs().flatten(1).mean(1)
        feature = (f_real - dis.features(generated)).abs().flatten(1).mean(1)
        return (1 - lam) * pixel + lam * feature

    with torch.enable_grad():
        for _ in range(steps):
            loss = loss_per_frame().sum()  # frames are independent (BatchNorm in eval mode)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
    with torch.no_grad():
        return loss_per_frame(), z.detach()


# --------------------------------------------------------------------------- disparity baseline (stereo)


def disparity_maps(images_uint8: np.ndarray, num_disparities: int = 16, block_size: int = 5) -> np.ndarray:
    """OpenCV StereoSGBM disparities of stereo dataset images (N, S, S, 6) -> float32 (N, S, S).

    Left RGB is channels 0-2, right 3-5. Disparities are in pixels (SGBM's fixed point / 16),
    invalid matches (negative) set to 0.
    """
    import cv2

    n, size = len(images_uint8), images_uint8.shape[1]
    num_disparities = max(16, 16 * (min(num_disparities, size // 2) // 16))
    sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=num_disparities, blockSize=block_size,
                                 P1=8 * block_size**2, P2=32 * block_size**2, uniquenessRatio=5)
    out = np.zeros((n, size, size), np.float32)
    for i in range(n):
        left = cv2.cvtColor(np.ascontiguousarray(images_uint8[i, ..., :3]), cv2.COLOR_RGB2GRAY)
        right = cv2.cvtColor(np.ascontiguousarray(images_uint8[i, ..., 3:6]), cv2.COLOR_RGB2GRAY)
        out[i] = np.maximum(sgbm.compute(left, right).astype(np.float32) / 16.0, 0.0)
    return out


class DisparityNet(nn.Module):
    """Disparity map (B, S, S) -> two fully connected layers -> traversable probability."""

    def __init__(self, size: int, hidden: int = 64, max_disparity: float = 16.0):
        super().__init__()
        self.size, self.max_disparity = size, max_disparity
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(size * size, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, 1))

    def logit(self, disparity: torch.Tensor) -> torch.Tensor:
        return self.fc(disparity / self.max_disparity).squeeze(1)  # (B,)

    def forward(self, disparity: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.logit(disparity))


def train_disparity(disparity: np.ndarray, labels: np.ndarray, val_disparity: np.ndarray, val_labels: np.ndarray, *,
                    seed: int, epochs: int = 200, batch_size: int = 64, lr: float = 1e-3, patience: int = 20,
                    max_disparity: float = 16.0) -> tuple[DisparityNet, dict]:
    torch.manual_seed(seed)
    model = DisparityNet(disparity.shape[-1], max_disparity=max_disparity)
    x, y = torch.from_numpy(disparity), torch.as_tensor(labels, dtype=torch.float32)
    vx, vy = torch.from_numpy(val_disparity), torch.as_tensor(val_labels, dtype=torch.float32)
    bce = nn.BCEWithLogitsLoss()
    info = fit(model, lambda idx: bce(model.logit(x[idx]), y[idx]), len(x), val_loss=lambda: float(bce(model.logit(vx), vy)),
               epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, patience=patience)
    return model, info


# --------------------------------------------------------------------------- linear head on fixed features (ResNet)


def train_linear(features: np.ndarray, labels: np.ndarray, val_features: np.ndarray, val_labels: np.ndarray, *,
                 seed: int, epochs: int = 300, batch_size: int = 64, lr: float = 1e-3, patience: int = 20) -> tuple[nn.Module, dict]:
    """Logistic regression (one Linear layer, BCE) on fixed features (n, d); inputs standardised on train."""
    torch.manual_seed(seed)
    x, vx = torch.from_numpy(features.astype(np.float32)), torch.from_numpy(val_features.astype(np.float32))
    mean, std = x.mean(0, keepdim=True), x.std(0, keepdim=True) + 1e-6
    linear = nn.Linear(x.shape[1], 1)
    model = nn.Sequential(_Standardise(mean, std), linear)
    y, vy = torch.as_tensor(labels, dtype=torch.float32), torch.as_tensor(val_labels, dtype=torch.float32)
    bce = nn.BCEWithLogitsLoss()
    info = fit(model, lambda idx: bce(model(x[idx]).squeeze(1), y[idx]), len(x),
               val_loss=lambda: float(bce(model(vx).squeeze(1), vy)), epochs=epochs, batch_size=batch_size, lr=lr,
               seed=seed, patience=patience)
    return model, info


class _Standardise(nn.Module):
    def __init__(self, mean: torch.Tensor, std: torch.Tensor):
        super().__init__()
        self.register_buffer("mean", mean)
        self.register_buffer("std", std)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std
