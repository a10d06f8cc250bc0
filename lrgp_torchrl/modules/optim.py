"""AdamW's step through its fused kernel directly (the agents' optimiser, thesis Tables A.1 and A.2:
AdamW, lr 3e-4).

``torch.optim.AdamW(fused=True).step()`` spends more time in Python than in its kernel on small
networks: per call it walks every parameter's state (``_init_group``), groups the tensors by device
and dtype and passes through its hooks and dynamo wrappers, about 85 us for the low agent's 10
tensors and 105 us for the high SAC agent's 20 on the 2-core AMD EPYC, against a kernel of 78 and
163 us (docs/speed.md, "The optimiser's step without its Python"). Written
by hand because torch has no lighter entry to the same kernel: :class:`FusedAdamWStep` keeps the
optimiser (its state, hyperparameters and ``state_dict`` are the optimiser's own, so checkpoints
are unchanged) and, once the optimiser's own first step has created that state, calls
``torch._fused_adamw_`` on the same lists with the same arguments that ``Optimizer.step`` would
pass it: the same kernel, bitwise the same parameters and moments (tests/test_optim.py). State
replaced by ``load_state_dict`` is read again before the next step. Anything it does not cover
(another optimiser, several parameter groups, hooks, a parameter without a gradient, amsgrad,
maximize, a tensor learning rate, a gradient scaler, parameters of several devices or dtypes)
goes through ``optimizer.step()`` itself.
"""
from __future__ import annotations

import torch
from torch.optim import optimizer as _optimizer_module

__all__ = ["FusedAdamWStep"]


class FusedAdamWStep:
    """``step()``: ``optimizer.step()`` of a ``torch.optim.AdamW(fused=True)``, cheaper per call
    (module docstring); ``zero_grad()``: ``optimizer.zero_grad(set_to_none=True)``."""

    def __init__(self, optimizer: torch.optim.Optimizer):
        self.optimizer = optimizer
        self._lists = None  # (params, exp_avgs, exp_avg_sqs, steps), built after the first step
        self._state = None  # the optimiser's state dict the lists were read from

    def covered(self) -> bool:
        """Whether the next ``step`` can call the kernel directly (else it is ``optimizer.step()``):
        one group of a fused AdamW without amsgrad, maximize, a tensor lr, hooks or a scaler."""
        opt = self.optimizer
        if type(opt) is not torch.optim.AdamW or len(opt.param_groups) != 1:
            return False
        g = opt.param_groups[0]
        if (not g["fused"] or g["amsgrad"] or g["maximize"] or g["differentiable"] or g["capturable"]
                or torch.is_tensor(g["lr"])):
            return False
        return not (opt._optimizer_step_pre_hooks or opt._optimizer_step_post_hooks
                    or _optimizer_module._global_optimizer_pre_hooks
                    or _optimizer_module._global_optimizer_post_hooks
                    or getattr(opt, "grad_scale", None) is not None or getattr(opt, "found_inf", None) is not None)

    def _read_lists(self):
        """The optimiser's per-parameter lists, or None where its state is not there yet (before its
        first step) or its parameters span several devices or dtypes."""
        opt = self.optimizer
        params = opt.param_groups[0]["params"]
        states = [opt.state.get(p) for p in params]
        if any(not s or "exp_avg" not in s for s in states):
            return None
        # Optimizer.step groups the tensors by device and dtype: one call covers one such group only
        first = params[0]
        if any(p.device != first.device or p.dtype != first.dtype for p in params):
            return None
        return (params, [s["exp_avg"] for s in states], [s["exp_avg_sq"] for s in states],
                [s["step"] for s in states])

    def step(self) -> None:
        opt = self.optimizer
        if not self.covered():
            opt.step()
            return
        lists = self._lists
        # load_state_dict gives the optimiser a new state dict (and new moment tensors)
        if lists is None or self._state is not opt.state or lists[0] is not opt.param_groups[0]["params"]:
            lists = self._lists = self._read_lists()
            self._state = opt.state
        grads = None if lists is None else [p.grad for p in lists[0]]
        if grads is None or any(g is None for g in grads):
            opt.step()  # creates the state on the first step; a parameter without a gradient is skipped there
            self._lists = None
            return
        group = opt.param_groups[0]
        params, exp_avgs, exp_avg_sqs, steps = lists
        beta1, beta2 = group["betas"]
        # what Optimizer.step -> adam -> _fused_adam passes for one CPU float32 group
        torch._foreach_add_(steps, 1)
        torch._fused_adamw_(params, grads, exp_avgs, exp_avg_sqs, [], steps, amsgrad=False, lr=group["lr"],
                            beta1=float(beta1), beta2=float(beta2), weight_decay=group["weight_decay"],
                            eps=group["eps"], maximize=False, grad_scale=None, found_inf=None)

    def zero_grad(self) -> None:
        if not self.covered():
            self.optimizer.zero_grad(set_to_none=True)
            return
        for p in self.optimizer.param_groups[0]["params"]:
            p.grad = None
