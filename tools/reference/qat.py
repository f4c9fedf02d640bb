"""Quantization-aware training (QAT) for the int8 core (docs/QUANTIZATION.md), used by ``train.py --qat``.

What it simulates, so that training sees the noise the int8 engine adds:

- **activations**: every tensor that the core gives its own per-tensor int8 scale (``model.ACT_HOOK`` call sites:
  each block's ``[pt ; vx]`` group, ``S``, ``V1``, ``U``, ``W2``, ``V2``, each MIL ``Ft_j``, the temporal output,
  the head's two hidden layers; all of them ReLU outputs, which the core stores unsigned, ``0..=L`` with
  ``L = 2^bits - 1``: 255 for 8-bit activations, 4095 for 12-bit ones, the blob's ``act_bits``) is replaced
  by ``s * clamp(round(x / s), 0, L)`` with ``s = amax / L``. The
  forward pass sees the rounded value, the backward pass the identity inside ``[0, amax]`` and 0 outside
  (straight-through estimator for the rounding, the true gradient of the clip). ``amax`` tracks
  the converter's ``--calib-method max`` (the largest ``|x|`` over a few hundred calibration scenes) as a decaying
  running maximum: ``amax <- max(batch max, decay * amax)``, updated while the module is in training mode; or (``ema``) as an
  exponential moving average of the batch maxima, ``amax <- decay * amax + (1 - decay) * batch max``, which clips
  the rare outliers (as the converter's ``percentile`` / ``mse`` scales do).
- **weights**: per output channel, symmetric, ``s_w[c] = max_k |W[c, k]| / 127`` over the feature columns (the
  conv: over all 9 offsets), as the converter does; the geometry columns (``point`` columns 0..2, ``to_point`` the
  last two) stay float, as in the core (int32). :class:`WeightQuant` swaps the quantized values in for the forward
  and backward pass and the float values back before the optimiser step: the gradient at the quantized weights
  updates the float weights (straight-through).
- **means and the residual**: every scatter-mean of a fake-quantized tensor (the voxel means ``V0`` of blocks 1-3, the
  MIL group means ``G``, the head's agent mean) is rounded to its input's grid, as the core's ``div_round``; the
  residual's two addends ``V1`` and ``Z`` are rounded to ``V2``'s grid (not clamped: the core adds them in int32 and
  clamps the sum) before the add, as the core requantizes both.
- not simulated: the input features' quantization (measured harmless, QUANTIZATION.md "Session 3"), biases (int32),
  the head outputs (int32), the requantization's rounding rule (round-to-nearest stands in for it).

The exported weights are the float weights; the converter calibrates and quantizes them as for any model.
"""

from __future__ import annotations

import torch
import torch.nn as nn

import model as M


class ActQuant:
    """The activation observer + fake quantizer, installed as ``model.ACT_HOOK`` by :meth:`install`."""

    def __init__(self, decay: float = 0.995, observer: str = "max", bits: int = 8):
        if observer not in ("max", "ema"):
            raise ValueError(f"observer {observer!r}: max or ema")
        if bits not in (8, 12):
            raise ValueError(f"bits {bits}: 8 or 12 (the core's act_bits)")
        self.decay, self.observer, self.levels = decay, observer, float(2**bits - 1)
        self.amax: dict[tuple[int, str], torch.Tensor] = {}

    def __call__(self, mod: nn.Module, tag: str, x: torch.Tensor) -> torch.Tensor:
        key = (id(mod), tag)
        with torch.no_grad():
            m = x.detach().abs().max() if x.numel() else x.new_zeros(())
            old = self.amax.get(key)
            if mod.training or old is None:  # frozen in eval mode (the per-epoch check)
                if old is not None:
                    d = self.decay
                    m = torch.maximum(m, d * old) if self.observer == "max" else d * old + (1.0 - d) * m
                self.amax[key] = m
            amax = self.amax[key]
        out = self.grid(x, amax, levels=self.levels)
        out._tpcn_amax = amax  # for the means of this tensor (:meth:`mean`)
        return out

    @staticmethod
    def grid(x: torch.Tensor, amax: torch.Tensor, clip: bool = True, levels: float = 255.0) -> torch.Tensor:
        """``x`` clipped to ``[0, amax]`` (true gradient: 0 outside) and rounded to its ``levels + 1`` values, the
        core's unsigned activations (gradient: straight through); with ``clip=False`` rounded to the same grid only."""
        amax = amax.clamp_min(1e-8)
        s = amax / levels
        if clip:  # where, not clamp: the gradient is 1 on the whole closed interval (clamp gives 1/2 at its ends)
            xc = torch.where(x < 0, torch.zeros_like(x), torch.where(x <= amax, x, amax.expand_as(x)))
        else:
            xc = x
        q = round_away(xc / s) * s
        return xc + (q - xc).detach()

    def mean(self, mod: nn.Module, tag: str, m: torch.Tensor, src: torch.Tensor) -> torch.Tensor:
        """A scatter-mean of ``src``, rounded to ``src``'s grid as the core's ``div_round`` does (identity where
        ``src`` was not fake-quantized: the input features)."""
        amax = getattr(src, "_tpcn_amax", None)
        return m if amax is None else self.grid(m, amax, levels=self.levels)

    def like(self, mod: nn.Module, tag: str, x: torch.Tensor) -> torch.Tensor:
        """``x`` rounded to the grid of tensor ``tag`` of ``mod`` (the residual's addends, requantized to ``V2``'s
        scale before the add); the identity before that tensor has a range."""
        amax = self.amax.get((id(mod), tag))
        return x if amax is None else self.grid(x, amax, clip=False, levels=self.levels)

    def install(self) -> "ActQuant":
        M.ACT_HOOK = self
        return self


def round_away(x: torch.Tensor) -> torch.Tensor:
    """Round half away from zero (the converter's rule; ``torch.round`` rounds half to even)."""
    return torch.sign(x) * torch.floor(x.abs() + 0.5)


def _feature_columns(name: str, w: torch.Tensor) -> slice:
    """Which columns of a weight the converter quantizes to int8 (the rest are geometry, int32)."""
    if name.endswith(".point.weight"):
        return slice(2, w.shape[1])
    if name.endswith(".voxel.to_point.weight"):
        return slice(0, w.shape[1] - 2)
    return slice(0, w.shape[-1])


def fake_quant_weight(name: str, w: torch.Tensor) -> torch.Tensor:
    """``w`` with its int8 columns rounded to the converter's per-output-channel grid (values, not integers)."""
    if w.dim() == 3:  # SubmConv [9, out, in]: one scale per output channel over the 9 offsets
        s = w.abs().amax(dim=(0, 2), keepdim=True).clamp_min(1e-12) / 127.0
        return torch.clamp(round_away(w / s), -127, 127) * s
    q = w.clone()
    cols = _feature_columns(name, w)
    part = w[:, cols]
    s = part.abs().amax(dim=1, keepdim=True).clamp_min(1e-12) / 127.0
    q[:, cols] = torch.clamp(round_away(part / s), -127, 127) * s
    return q


class WeightQuant:
    """``with wq: loss = ...; loss.backward()`` runs forward and backward on the int8-rounded weights, then
    puts the float weights back (their ``.grad`` is kept), so that ``opt.step()`` updates the float weights."""

    def __init__(self, model: nn.Module):
        self.params = [(n, p) for n, p in model.named_parameters() if n.endswith(".weight")]
        self._saved: list[torch.Tensor] = []

    def __enter__(self):
        with torch.no_grad():
            self._saved = [p.data.clone() for _, p in self.params]
            for n, p in self.params:
                p.data.copy_(fake_quant_weight(n, p.data))
        return self

    def __exit__(self, *exc):
        with torch.no_grad():
            for (_, p), s in zip(self.params, self._saved):
                p.data.copy_(s)
        self._saved = []
        return False
