"""Exact torch Adam for K learners whose parameters are stacked along a member axis.

A single learner's torch optimizer steps parameters p_0, …, p_{n-1} ("slots"),
each with its own step count t_i and moments m_i, v_i (Adam is per tensor).
``StackedAdam`` holds the same for K members at once: slot i of member k is
the concatenation of member k's parts of the pieces of slot i (a piece is a
stacked tensor and its member axis: 0 for (K, …), 1 for (G, K, …), whose
member-k part is then the G contiguous blocks [g, k]), so member k's Adam
equals the single learner's element by element, with its own t_{i,k}:

    m ← β1 m + (1 - β1) g,   v ← β2 v + (1 - β2) g²
    p ← p - lr · (m / (1 - β1^t)) / (sqrt(v / (1 - β2^t)) + ε)

One call steps whichever members a slot steps this update (``stepping[i]``,
bool (K,)): when it is all K and their counts agree, the whole stacked pieces
go to ``torch._fused_adam_`` (the kernel ``torch.optim.Adam(fused=True)``
runs, see torch/optim/adam.py ``_fused_adam``), else member k's contiguous
blocks of them (the kernel reads its tensors as contiguous); a member that
does not step changes in nothing. Step counts live on the
host (the schedule) and on the device (what the kernel reads), so a step
needs no host-device copy.

    adam = StackedAdam(pieces, members=K, param_groups=single_opt.state_dict()["param_groups"])
    adam.step(grads, stepping=[critic_members, policy_members])
    single_opt.load_state_dict(adam.member_state_dict(k))   # torch's own format
    adam.load_member_state_dict(k, single_opt.state_dict())
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from scenaug.common.errors import CheckpointError

_HYPER = ("lr", "betas", "eps", "weight_decay", "amsgrad", "maximize")
"""The Adam hyper-parameters a member's checkpoint must share with the stack (one kernel call steps all)."""

Piece = tuple[torch.Tensor, int]
"""A stacked tensor and the position of its member axis (0 or 1)."""


def member_parts(t: torch.Tensor, axis: int, k: int) -> list[torch.Tensor]:
    """Member k's contiguous blocks of stacked ``t``, in the single learner's order."""
    return [t[k]] if axis == 0 else list(t[:, k].unbind(0))


class StackedAdam:
    """Per-member torch Adam (fused kernel) over stacked parameter pieces.

    ``pieces[i]`` lists the stacked tensors (contiguous) and their member axes
    whose member-k parts, flattened and concatenated, form slot i of member k;
    ``shapes[i]`` is that slot's shape in the single learner (for the state
    dicts). ``param_groups`` is the single optimizer's (one group), kept as the
    template of ``member_state_dict`` and the source of the hyper-parameters.
    """

    def __init__(
        self,
        pieces: Sequence[Sequence[Piece]],
        shapes: Sequence[tuple[int, ...]],
        members: int,
        param_groups: list[dict[str, Any]],
    ) -> None:
        if len(param_groups) != 1 or not param_groups[0].get("fused"):
            raise RuntimeError(
                "stacked learner: needs torch's fused Adam (torch._fused_adam_), which this torch/device lacks"
            )
        if not hasattr(torch, "_fused_adam_"):  # pragma: no cover - torch < 2.0
            raise RuntimeError("stacked learner: this torch has no torch._fused_adam_")
        self.pieces = [[t for t, _ in slot] for slot in pieces]
        self.axes = [[axis for _, axis in slot] for slot in pieces]
        self.shapes = [tuple(s) for s in shapes]
        self.members = members
        self.param_groups = copy.deepcopy(param_groups)
        group = self.param_groups[0]
        if group["amsgrad"] or group["maximize"] or group["weight_decay"]:
            raise RuntimeError("stacked learner: Adam with amsgrad, maximize or weight decay is not supported")
        self.lr, (self.beta1, self.beta2), self.eps = float(group["lr"]), group["betas"], float(group["eps"])
        self.exp_avg = [[torch.zeros_like(p) for p in slot] for slot in self.pieces]
        self.exp_avg_sq = [[torch.zeros_like(p) for p in slot] for slot in self.pieces]
        device = self.pieces[0][0].device
        self.steps = np.zeros((len(self.pieces), members), dtype=np.int64)
        """t_{i,k}: host copy, for the schedule and the state dicts."""
        self._steps_dev = torch.zeros((len(self.pieces), members), dtype=torch.float32, device=device)
        """t_{i,k} as the kernel reads it (float32 on the parameters' device, as torch keeps it)."""
        self._step_views = [list(row.unbind()) for row in self._steps_dev]

    @torch.no_grad()
    def step(self, grads: Sequence[Sequence[torch.Tensor]], stepping: Sequence[np.ndarray]) -> None:
        """One Adam step of slot i for the members ``stepping[i]`` (bool (K,)) with
        gradients ``grads[i]`` (shaped like ``pieces[i]``); slots past
        ``len(stepping)`` and members not stepping are left as they are."""
        axes = self.axes
        lists: tuple[list[torch.Tensor], ...] = ([], [], [], [], [])
        for i, mask in enumerate(stepping):
            if not mask.any():
                continue
            moments = (self.pieces[i], grads[i], self.exp_avg[i], self.exp_avg_sq[i])
            if mask.all() and (self.steps[i] == self.steps[i, 0]).all():
                self._steps_dev[i].add_(1.0)  # one count serves every member
                for out, tensors in zip(lists, moments):
                    out.extend(tensors)
                lists[4].extend([self._step_views[i][0]] * len(self.pieces[i]))
            else:
                members = np.flatnonzero(mask).tolist()
                views = [self._step_views[i][k] for k in members]
                torch._foreach_add_(views, 1.0)
                for k, view in zip(members, views):
                    n_parts = 0
                    for out, tensors in zip(lists, moments):
                        parts = [part for t, axis in zip(tensors, axes[i]) for part in member_parts(t, axis, k)]
                        out.extend(parts)
                        n_parts = len(parts)
                    lists[4].extend([view] * n_parts)
            self.steps[i] += mask
        if lists[0]:
            params, grad_list, exp_avg, exp_avg_sq, steps = lists
            torch._fused_adam_(
                params, grad_list, exp_avg, exp_avg_sq, [], steps,
                lr=self.lr, beta1=self.beta1, beta2=self.beta2, weight_decay=0.0, eps=self.eps,
                amsgrad=False, maximize=False,
            )  # fmt: skip

    def member_state_dict(self, k: int) -> dict[str, Any]:
        """Member k's optimizer as ``torch.optim.Adam.state_dict()`` of the single
        learner: no entry for a slot that never stepped, as torch keeps none."""
        state: dict[int, dict[str, torch.Tensor]] = {}
        for i, shape in enumerate(self.shapes):
            if self.steps[i, k] == 0:
                continue
            state[i] = {
                "step": self._steps_dev[i, k].clone(),
                "exp_avg": self._member_flat(self.exp_avg[i], i, k).view(shape),
                "exp_avg_sq": self._member_flat(self.exp_avg_sq[i], i, k).view(shape),
            }
        return {"state": state, "param_groups": copy.deepcopy(self.param_groups)}

    def check_member_state_dict(self, state: dict[str, Any]) -> None:
        """Raise CheckpointError unless ``state`` (a single learner's
        ``Adam.state_dict()``) has this optimizer's slots, sizes and hyper-parameters."""
        groups = state["param_groups"]
        if len(groups) != 1 or len(groups[0]["params"]) != len(self.pieces):
            raise CheckpointError(f"sac: checkpoint's optimizer does not have this learner's {len(self.pieces)} tensors")
        for key in _HYPER:
            if groups[0][key] != self.param_groups[0][key]:
                raise CheckpointError(
                    f"sac: checkpoint's Adam {key}={groups[0][key]!r} differs from this learner's "
                    f"{self.param_groups[0][key]!r} (the members share one optimizer step)"
                )
        for i, shape in enumerate(self.shapes):
            for name, value in state["state"].get(groups[0]["params"][i], {}).items():
                if name != "step" and value.numel() != math.prod(shape):
                    raise CheckpointError(
                        f"sac: checkpoint's Adam {name} of tensor {i} has {value.numel()} values, expected {math.prod(shape)}"
                    )

    @torch.no_grad()
    def load_member_state_dict(self, k: int, state: dict[str, Any]) -> None:
        """Set member k from a single learner's ``Adam.state_dict()``, after
        ``check_member_state_dict`` (so a mismatch changes nothing)."""
        self.check_member_state_dict(state)
        params = state["param_groups"][0]["params"]
        for i, shape in enumerate(self.shapes):
            slot = state["state"].get(params[i], {})
            count = int(round(float(slot["step"]))) if slot else 0
            for name, buffers in (("exp_avg", self.exp_avg[i]), ("exp_avg_sq", self.exp_avg_sq[i])):
                flat = slot[name].reshape(-1) if slot else torch.zeros(math.prod(shape))
                blocks = [b for t, axis in zip(buffers, self.axes[i]) for b in member_parts(t, axis, k)]
                for block, part in zip(blocks, flat.split([b.numel() for b in blocks])):
                    block.copy_(part.view_as(block))
            self.steps[i, k] = count
            self._steps_dev[i, k] = float(count)

    def _member_flat(self, buffers: list[torch.Tensor], i: int, k: int) -> torch.Tensor:
        return torch.cat([b.reshape(-1) for t, axis in zip(buffers, self.axes[i]) for b in member_parts(t, axis, k)])
