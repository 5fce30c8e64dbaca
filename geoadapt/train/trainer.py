"""The :class:`Trainer`: runs a recipe's objective phases step by step, logs, validates, checkpoints, resumes.

One step = ``train.accumulation`` micro-batches; for each phase of the objective in order (ColonAdapter:
``flow`` then ``main``), the phase's gradients are accumulated over the micro-batches, checked for NaN/inf,
clipped, and its own optimiser and scheduler step. A warm-up stage (``train.warmup_stage``) runs first with only
some phases (the flow net's warm-up on the same video, so nothing has to come from outside).

Files under ``out_dir``: ``checkpoint.pt`` (latest, atomic), ``train_log.jsonl`` (one line per step: losses and
terms of every phase), ``recipe.yaml`` (resolved), ``tb/`` (TensorBoard), and at the end the run folder's files
(:func:`geoadapt.run.save_run`: ``run.json``, ``adapters.safetensors``, ``backbone.safetensors`` when base weights
trained or started random), from which :func:`geoadapt.load_run` rebuilds the model.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import random
import time
from itertools import islice
from pathlib import Path
from typing import Any, Callable, Dict, Iterator, List, Optional, Tuple, Union

import numpy as np
import torch
import yaml
from torch import nn
from torch.utils.data import DataLoader, DistributedSampler, Sampler

from ..recipe import RecipeConfig, RecipeError, build_dataset, build_model, build_objective, check_components
from ..run import save_run
from .checkpoint import (CHECKPOINT_VERSION, atomic_save, load_checkpoint, load_trainable_state_dict, rng_state,
                         set_rng_state, trainable_state_dict)
from .parameters import parameter_report, phase_parameters
from .distributed import DistributedContext
from .run_folder import RunFolder
from .validation import validate

__all__ = ["Trainer", "NonFiniteLossError", "autocast_dtype"]

logger = logging.getLogger("geoadapt.train")


def autocast_dtype(precision: str, device: torch.device) -> Optional[torch.dtype]:
    """The autocast dtype of ``train.precision`` on ``device``, None for float32.

    ``auto``: bfloat16 on a GPU that supports it, float16 on older GPUs, float32 on the CPU.
    """
    if precision == "auto":
        if device.type != "cuda":
            return None
        return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
    return {"fp32": None, "bf16": torch.bfloat16, "fp16": torch.float16}[precision]


class NonFiniteLossError(RuntimeError):
    """More steps had a NaN/inf loss or gradient than ``train.max_bad_steps`` allows."""


class _ObjectiveStep(nn.Module):
    """Model and objective as one module, so that DDP sees every phase's forward (``objective(batch, model, phase)``)."""

    def __init__(self, model: nn.Module, objective: nn.Module) -> None:
        super().__init__()
        self.model = model
        self.objective = objective

    def forward(self, batch: Dict[str, Any], phase: str):
        return self.objective(batch, self.model, phase)


class _SkipSampler(Sampler):
    """The indices of ``sampler`` after the first ``skip``: resuming in the middle of an epoch without loading."""

    def __init__(self, sampler: Sampler, skip: int) -> None:
        self.sampler = sampler
        self.skip = skip

    def __iter__(self) -> Iterator[int]:
        return islice(iter(self.sampler), self.skip, None)

    def __len__(self) -> int:
        return max(0, len(self.sampler) - self.skip)


def _seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    random.seed(seed)


class _SeededSamples(torch.utils.data.Dataset):
    """``dataset`` whose every sample draws its augmentation (flips, crops) from its own seed (seed, epoch, index).

    So the augmentation of a sample is the same whichever process, data-loader worker or resumed run reads it,
    and differs between samples, ranks (which read different samples) and epochs. The caller's RNG streams
    (dropout, ...) are left as they were.
    """

    def __init__(self, dataset: torch.utils.data.Dataset, seed: int) -> None:
        self.dataset = dataset
        self.seed = seed
        self.epoch = 0

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, index: int) -> Any:
        states = torch.get_rng_state(), np.random.get_state(), random.getstate()
        _seed_everything(int(np.random.SeedSequence([self.seed, self.epoch, index]).generate_state(1)[0]))
        try:
            return self.dataset[index]
        finally:
            torch.set_rng_state(states[0])
            np.random.set_state(states[1])
            random.setstate(states[2])


def _to_device(batch: Any, device: torch.device) -> Any:
    if isinstance(batch, torch.Tensor):
        return batch.to(device, non_blocking=True)
    if isinstance(batch, dict):
        return {k: _to_device(v, device) for k, v in batch.items()}
    if isinstance(batch, (list, tuple)):
        return type(batch)(_to_device(v, device) for v in batch)
    return batch


def _as_float(value: Any) -> float:
    return float(value.detach().float()) if isinstance(value, torch.Tensor) else float(value)


def _lr_factor(schedule, steps_per_epoch: int, total_steps: int):
    """The multiplier of the base lr after ``step`` optimiser steps, for ``LambdaLR``."""
    period = schedule.step_size * (steps_per_epoch if schedule.unit == "epoch" else 1)

    def factor(step: int) -> float:
        warm = min(1.0, (step + 1) / schedule.warmup_steps) if schedule.warmup_steps else 1.0
        if schedule.name == "step":
            return warm * schedule.gamma ** math.floor(step / period)
        if schedule.name == "cosine":
            progress = min(1.0, step / max(1, total_steps))
            ratio = schedule.min_lr_ratio
            return warm * (ratio + (1 - ratio) * 0.5 * (1 + math.cos(math.pi * progress)))
        return warm

    return factor


class Trainer:
    """Train a recipe.

    Args:
        recipe: a checked recipe (:func:`geoadapt.load_recipe`).
        out_dir: where checkpoints, logs and the adapter file go.
        resume: a checkpoint (or a folder holding ``checkpoint.pt``) to continue from exactly.
        progress: show the progress bar (rank 0 only).
        overwrite: start afresh in an ``out_dir`` that holds an earlier run (its files are removed); without it
            (and without ``resume``) such a folder is refused. The folder is locked while the run lasts.

    Under ``torchrun`` every process builds the same parts; DDP averages the gradients, each process reads its
    own shard (``DistributedSampler``), and only rank 0 logs and writes files. ``train.batch_size`` is per process.
    """

    def __init__(self, recipe: RecipeConfig, out_dir: Union[str, Path], *, resume: Optional[Union[str, Path]] = None,
                 progress: bool = True, overwrite: bool = False) -> None:
        recipe.require_env()
        check_components(recipe)  # names and options, before anything is built
        self.recipe = recipe
        self.config = recipe.train
        self.out_dir = Path(out_dir)
        self.progress = progress
        self.dist = DistributedContext.from_environment(self.config.device)
        self.device = self.dist.device
        resume_payload = self._check_run_folder(resume, overwrite)
        self.dataset = build_dataset(recipe)  # first: it checks the files, and a bad path should fail fast
        _seed_everything(self.config.seed)

        self.model = build_model(recipe, self.device)
        self.objective = build_objective(recipe).to(self.device)
        self.phases = tuple(self.config.phases or self.objective.phases)
        self._check_phases(self.phases, "train.phases")
        stage = self.config.warmup_stage
        self.warmup_phases = tuple(stage.phases) if stage is not None else ()
        if stage is not None:
            self._check_phases(self.warmup_phases, "train.warmup_stage.phases")
        self.groups = phase_parameters(self.objective, self.model, tuple(dict.fromkeys(self.phases + self.warmup_phases)))
        for phase in dict.fromkeys(self.phases + self.warmup_phases):
            if not self.groups[phase]:
                raise RecipeError(f"phase {phase!r} of objective {recipe.objective.name!r} has no trainable "
                                  "parameters: check backbone.freeze, the adapters and train.phases")
        # Model and objective start alike on every process; from here each rank draws its own stream (dropout).
        _seed_everything(self.config.seed + self.dist.rank)
        self.report = parameter_report(self.model, self.objective)
        if self.dist.is_main:
            logger.info("%s", self.report)

        self.step_module: nn.Module = _ObjectiveStep(self.model, self.objective)
        if self.dist.enabled:
            self.step_module = nn.parallel.DistributedDataParallel(
                self.step_module, device_ids=[self.device.index] if self.device.type == "cuda" else None,
                find_unused_parameters=True)  # each phase uses only its own parameters

        self.samples = _SeededSamples(self.dataset, self.config.seed)
        self.sampler = DistributedSampler(self.dataset, num_replicas=self.dist.world_size, rank=self.dist.rank,
                                          shuffle=True, seed=self.config.seed, drop_last=True)
        micro_batches = len(self.sampler) // self.config.batch_size
        self.steps_per_epoch = micro_batches // self.config.accumulation
        if self.steps_per_epoch == 0:
            raise RecipeError(f"data set {recipe.data.name!r} split {recipe.data.split!r} has {len(self.dataset)} "
                              f"samples, fewer than one step needs (train.batch_size {self.config.batch_size} x "
                              f"train.accumulation {self.config.accumulation} x {self.dist.world_size} processes)")
        self.warmup_stage_steps = self._stage_length(stage.steps, stage.epochs) if stage is not None else 0
        self.main_steps = self._stage_length(self.config.steps, self.config.epochs)
        self.total_steps = self.warmup_stage_steps + self.main_steps

        self._build_optimisers()
        self.step = 0
        self.epoch = 0
        self.batches_in_epoch = 0
        self.bad_steps = 0
        self._batches: Optional[Iterator[Any]] = None
        self._writer = None
        self._val_dataset = None
        self._claim_run_folder(resume_payload, overwrite)

    # ------------------------------------------------------------------ the run folder

    def _check_run_folder(self, resume: Optional[Union[str, Path]], overwrite: bool) -> Optional[tuple]:
        """Before anything slow is built: read the ``resume`` checkpoint (``(path, payload)``, or None) and check
        that ``out_dir`` may take this run (:meth:`RunFolder.check`)."""
        payload = _read_resume_checkpoint(resume) if resume is not None else None
        self.run_folder = RunFolder(self.out_dir)
        if self.dist.is_main:
            self.run_folder.check(resume=payload is not None, overwrite=overwrite)
        return payload

    def _claim_run_folder(self, resume_payload: Optional[tuple], overwrite: bool) -> None:
        """Lock ``out_dir`` until :meth:`fit` ends (rank 0), then restore the resumed state, if any."""
        if self.dist.is_main:
            self.run_folder.claim(resume=resume_payload is not None, overwrite=overwrite)
        if resume_payload is not None:
            self._resume(*resume_payload)

    # ------------------------------------------------------------------ building helpers

    def _check_phases(self, phases, place: str) -> None:
        unknown = [p for p in phases if p not in self.objective.phases]
        if unknown or not phases:
            raise RecipeError(f"recipe key {place}: {unknown or '[]'} not among the phases of objective "
                              f"{self.recipe.objective.name!r}: {list(self.objective.phases)}")

    def _stage_length(self, steps: Optional[int], epochs: Optional[float]) -> int:
        if steps is not None:
            return steps
        return max(1, round(epochs * self.steps_per_epoch)) if epochs else 0

    def _build_optimisers(self) -> None:
        """One optimiser, scheduler and (under fp16) gradient scaler per phase; the autocast dtype."""
        self.optimizers = {phase: self._make_optimizer(phase) for phase in self.groups}
        self.amp_dtype = autocast_dtype(self.config.precision, self.device)
        # float16 overflows where bfloat16 does not: its gradients go through a scaler, one per phase's optimiser.
        self.scalers = ({phase: torch.amp.GradScaler(self.device.type) for phase in self.groups}
                        if self.amp_dtype == torch.float16 else {})
        if self.dist.is_main:
            logger.info("precision %s: %s", self.config.precision,
                        f"{self.amp_dtype} autocast" if self.amp_dtype is not None else "float32")
        self.schedulers = {
            phase: torch.optim.lr_scheduler.LambdaLR(
                optimizer, _lr_factor(self.config.schedule, self.steps_per_epoch, self.main_steps))
            for phase, optimizer in self.optimizers.items()}

    def _make_optimizer(self, phase: str) -> torch.optim.Optimizer:
        config = self.config
        lr = config.phase_lr.get(phase, config.lr)
        parameters = self.groups[phase]
        if config.optimizer == "adam":
            return torch.optim.Adam(parameters, lr=lr, betas=config.betas, weight_decay=config.weight_decay)
        if config.optimizer == "adamw":
            return torch.optim.AdamW(parameters, lr=lr, betas=config.betas, weight_decay=config.weight_decay)
        return torch.optim.SGD(parameters, lr=lr, momentum=config.momentum, weight_decay=config.weight_decay)

    def _autocast(self):
        if self.amp_dtype is None:
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=self.amp_dtype)

    # ------------------------------------------------------------------ data

    def _next_batch(self) -> Any:
        while True:
            if self._batches is None:
                self.sampler.set_epoch(self.epoch)
                skip = self.batches_in_epoch * self.config.batch_size
                # Its own generator, so that making an iterator never draws from the global RNG (exact resume).
                self.samples.epoch = self.epoch
                loader = DataLoader(self.samples, batch_size=self.config.batch_size,
                                    sampler=_SkipSampler(self.sampler, skip), drop_last=True,
                                    num_workers=self.recipe.data.num_workers,
                                    generator=torch.Generator().manual_seed(self.config.seed + self.epoch),
                                    pin_memory=self.device.type == "cuda")
                self._batches = iter(loader)
            try:
                batch = next(self._batches)
            except StopIteration:
                self._batches = None
                self.epoch += 1
                self.batches_in_epoch = 0
                continue
            self.batches_in_epoch += 1
            return _to_device(batch, self.device)

    # ------------------------------------------------------------------ one step

    def _accumulate(self, phase: str, micro_batches: List[Any]) -> Tuple[Dict[str, float], List[str]]:
        """Forward and backward of every micro-batch (loss scaled under fp16); the mean terms and non-finite ones."""
        scaler = self.scalers.get(phase)
        logged: Dict[str, float] = {}
        bad_terms: List[str] = []
        count = len(micro_batches)
        for index, batch in enumerate(micro_batches):
            sync = self.dist.enabled and index < count - 1
            with (self.step_module.no_sync() if sync else contextlib.nullcontext()), self._autocast():
                loss, terms = self.step_module(batch, phase)
            (scaler.scale(loss / count) if scaler is not None else loss / count).backward()
            values = {"loss": _as_float(loss), **{name: _as_float(v) for name, v in terms.items()}}
            for name, value in values.items():
                logged[name] = logged.get(name, 0.0) + value / count
                if not math.isfinite(value) and name not in bad_terms:
                    bad_terms.append(name)
        return logged, bad_terms

    def _phase_update(self, phase: str, micro_batches: List[Any]) -> Dict[str, float]:
        """Accumulate, check, clip and apply one phase's gradients; returns its logged values.

        Under fp16 an overflowing gradient (finite loss) is the scaler's business: it skips the update and lowers
        the scale, and the step does not count as bad.
        """
        optimizer, scaler = self.optimizers[phase], self.scalers.get(phase)
        optimizer.zero_grad(set_to_none=True)
        logged, bad_terms = self._accumulate(phase, micro_batches)
        if scaler is not None:
            scaler.unscale_(optimizer)
            logged["loss_scale"] = float(scaler.get_scale())
        clip = self.config.grad_clip if self.config.grad_clip is not None else float("inf")
        grad_norm = float(torch.nn.utils.clip_grad_norm_(self.groups[phase], clip))
        logged["grad_norm"] = grad_norm
        if not math.isfinite(grad_norm) and not bad_terms and scaler is None:
            bad_terms.append("gradient")
        if self.dist.any_true(bool(bad_terms)):
            optimizer.zero_grad(set_to_none=True)
            logged["skipped"] = 1.0
            logger.warning("step %d phase %s: non-finite %s; update skipped", self.step + 1, phase,
                           ", ".join(bad_terms) or "values on another process")
            if scaler is not None:
                scaler.update()  # ends its step (an unscale_ must be followed by update before the next one)
        elif scaler is not None:
            scaler.step(optimizer)  # skips the update itself when the gradients overflowed
            scaler.update()
            if math.isfinite(grad_norm):
                self.schedulers[phase].step()
        else:
            optimizer.step()
            self.schedulers[phase].step()  # a skipped update does not advance the schedule (as with AMP)
        return logged

    def train_step(self) -> Dict[str, float]:
        """One optimiser step of every phase of the current stage; returns ``{"phase/term": value}``."""
        phases = self.warmup_phases if self.step < self.warmup_stage_steps else self.phases
        micro_batches = [self._next_batch() for _ in range(self.config.accumulation)]
        values: Dict[str, float] = {}
        skipped = False
        for phase in phases:
            logged = self._phase_update(phase, micro_batches)
            skipped |= logged.pop("skipped", 0.0) > 0
            values.update({f"{phase}/{name}": value for name, value in logged.items()})
            values[f"{phase}/lr"] = self.optimizers[phase].param_groups[0]["lr"]
        self.step += 1
        if skipped:
            self.bad_steps += 1
            if self.bad_steps > self.config.max_bad_steps:
                raise NonFiniteLossError(f"{self.bad_steps} steps had non-finite losses or gradients, more than "
                                         f"train.max_bad_steps={self.config.max_bad_steps}; see the warnings above "
                                         "for the terms at fault")
        return values

    # ------------------------------------------------------------------ the loop

    def fit(self, after_step: Optional[Callable[["Trainer"], None]] = None) -> List[Dict[str, float]]:
        """Train to the end (or continue a resumed run); returns the logged values of the steps run here.

        ``after_step(trainer)``, when given, runs after every step (and its checkpoint), e.g. to evaluate at chosen
        steps. The RNG states are restored after it, so it cannot change the training that follows.
        """
        self.model.train()
        self.objective.train()
        history: List[Dict[str, float]] = []
        if self.dist.is_main:
            self._start_files()
        bar = self._progress_bar()
        started, started_step = time.perf_counter(), self.step
        try:
            while self.step < self.total_steps:
                values = self.train_step()
                history.append(values)
                if self.dist.is_main:
                    self._log_step(values, started, started_step)
                    if bar is not None:
                        bar.update(1)
                        losses = {k.split("/")[0]: v for k, v in values.items() if k.endswith("/loss")}
                        bar.set_postfix({k: f"{v:.4g}" for k, v in losses.items()})
                if self.config.val_every and self.step % self.config.val_every == 0:
                    self.run_validation()
                if self.step % self.config.checkpoint_every == 0:
                    self.save_checkpoint()
                if after_step is not None:
                    state = rng_state()
                    after_step(self)
                    set_rng_state(state)
            if not self.config.val_every or self.step % self.config.val_every:
                self.run_validation()
            self._check_trained_values()
            self.save_checkpoint()
            self._save_final()
        finally:
            if bar is not None:
                bar.close()
            if self._writer is not None:
                self._writer.close()
            self.run_folder.release()
        return history

    def _check_trained_values(self) -> None:
        """Refuse to finish a run whose every step was skipped, or whose trained values are NaN/inf (an lr of
        NaN with SGD turns every weight NaN in one update, and each later step is then skipped)."""
        if self.step and self.bad_steps >= self.step:
            raise NonFiniteLossError(f"all {self.step} steps were skipped for non-finite losses or gradients; "
                                     "nothing was trained (see the warnings above for the terms at fault)")
        values = {**trainable_state_dict(self.model), **self.objective.state_dict()}
        bad = {name: int((~torch.isfinite(v)).sum()) for name, v in values.items()
               if torch.is_floating_point(v) and not bool(torch.isfinite(v).all())}
        if bad:
            total = sum(v.numel() for v in values.values() if torch.is_floating_point(v))
            raise NonFiniteLossError(f"{sum(bad.values())} of {total} trained values are NaN or inf after step "
                                     f"{self.step}, in {len(bad)} tensor(s) such as {', '.join(list(bad)[:3])}; "
                                     "no adapters were written (check train.lr and the losses)")

    def _progress_bar(self):
        if not (self.progress and self.dist.is_main):
            return None
        from tqdm.auto import tqdm

        return tqdm(total=self.total_steps, initial=self.step, desc=self.recipe.name, unit="step", dynamic_ncols=True)

    def _start_files(self) -> None:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        (self.out_dir / "recipe.yaml").write_text(yaml.safe_dump(self.recipe.to_dict(), sort_keys=False))
        logger.info("%d steps (%d of them in the warm-up stage, lr warm-up %d steps), %d per epoch, %d process(es), "
                    "device %s", self.total_steps, self.warmup_stage_steps, self.config.schedule.warmup_steps,
                    self.steps_per_epoch, self.dist.world_size, self.device)
        from torch.utils.tensorboard import SummaryWriter

        self._writer = SummaryWriter(str(self.out_dir / "tb"), purge_step=self.step + 1 if self.step else None)

    def _log_step(self, values: Dict[str, float], started: float, started_step: int) -> None:
        with open(self.out_dir / "train_log.jsonl", "a") as log:
            log.write(json.dumps({"step": self.step, "epoch": self.epoch, **values}) + "\n")
        if self._writer is not None and self.step % self.config.log_every == 0:
            for name, value in values.items():
                self._writer.add_scalar(f"train/{name}", value, self.step)
            elapsed = time.perf_counter() - started
            self._writer.add_scalar("train/steps_per_second", (self.step - started_step) / max(elapsed, 1e-9),
                                    self.step)

    # ------------------------------------------------------------------ validation

    def run_validation(self) -> Optional[Dict[str, float]]:
        """Validation on ``data.val_split`` (rank 0; the others wait). Training RNG states are left untouched."""
        if self.recipe.data.val_split is None:
            return None
        metrics = None
        if self.dist.is_main:
            if self._val_dataset is None:
                self._val_dataset = build_dataset(self.recipe, self.recipe.data.val_split)
            state = rng_state()
            try:
                metrics = validate(self.model, self.objective, self._val_dataset, self.recipe, self.device,
                                   self._autocast, writer=self._writer, step=self.step)
            finally:
                set_rng_state(state)
                self.model.train()
                self.objective.train()
            with open(self.out_dir / "val_log.jsonl", "a") as log:
                log.write(json.dumps({"step": self.step, **metrics}) + "\n")
        self.dist.barrier()
        return metrics

    # ------------------------------------------------------------------ checkpoints

    @property
    def checkpoint_path(self) -> Path:
        return self.out_dir / "checkpoint.pt"

    def save_checkpoint(self) -> None:
        """Write ``checkpoint.pt`` atomically (rank 0, with every rank's RNG states)."""
        rng_per_rank = self.dist.gather(rng_state())
        if self.dist.is_main:
            atomic_save({
                "version": CHECKPOINT_VERSION,
                "step": self.step,
                "epoch": self.epoch,
                "batches_in_epoch": self.batches_in_epoch,
                "bad_steps": self.bad_steps,
                "model": trainable_state_dict(self.model),
                "objective": {k: v.detach().cpu() for k, v in self.objective.state_dict().items()},
                "optimizers": {phase: o.state_dict() for phase, o in self.optimizers.items()},
                "schedulers": {phase: s.state_dict() for phase, s in self.schedulers.items()},
                "rng": rng_per_rank[0],
                "rng_per_rank": rng_per_rank,
                "scalers": {phase: scaler.state_dict() for phase, scaler in self.scalers.items()},
                "recipe": self.recipe.to_dict(),
                "recipe_name": self.recipe.name,
                "world_size": self.dist.world_size,
            }, self.checkpoint_path)
        self.dist.barrier()

    def _resume(self, path: Path, payload: Dict[str, Any]) -> None:
        changed = _changed_keys(payload["recipe"], self.recipe.to_dict())
        if changed:
            logger.warning("resuming %s with a recipe that differs in %s", path, ", ".join(changed))
        if payload["world_size"] != self.dist.world_size:
            logger.warning("checkpoint %s was written with %d process(es), resuming with %d: the data order differs",
                           path, payload["world_size"], self.dist.world_size)
        try:
            load_trainable_state_dict(self.model, payload["model"])
            load_trainable_state_dict(self.objective, payload["objective"])
        except ValueError as error:
            made_with = payload.get("recipe_name", "another recipe")
            raise ValueError(f"--resume {path}: {error}; it was made with recipe {made_with!r}, which differs from "
                             f"this one ({self.recipe.name!r}) in {', '.join(changed[:8]) or 'no key'}") from None
        if set(payload["optimizers"]) != set(self.optimizers):
            raise ValueError(f"checkpoint {path} has optimisers for phases {sorted(payload['optimizers'])}, "
                             f"this run has {sorted(self.optimizers)}")
        for phase, optimizer in self.optimizers.items():
            optimizer.load_state_dict(payload["optimizers"][phase])
            self.schedulers[phase].load_state_dict(payload["schedulers"][phase])
        self.step = payload["step"]
        self.epoch = payload["epoch"]
        self.batches_in_epoch = payload["batches_in_epoch"]
        self.bad_steps = payload["bad_steps"]
        own = payload.get("rng_per_rank", [payload["rng"]])
        if self.dist.rank < len(own):
            set_rng_state(own[self.dist.rank])
        else:  # more processes than wrote the checkpoint: a stream of its own, never another rank's
            _seed_everything(self.config.seed + self.dist.rank + self.dist.world_size * payload["step"])
        saved_scalers = payload.get("scalers", {})
        for phase, scaler in self.scalers.items():
            if phase in saved_scalers:  # absent when the checkpoint was written at another precision
                scaler.load_state_dict(saved_scalers[phase])
        if self.dist.is_main:
            self.run_folder.cut_logs_to_step(self.step)
        logger.info("resumed %s at step %d (epoch %d)", path, self.step, self.epoch)

    def _save_final(self) -> None:
        """The run folder :func:`geoadapt.load_run` rebuilds this model from (rank 0 only)."""
        if self.dist.is_main:
            save_run(self.model, self.recipe, self.out_dir)


def _read_resume_checkpoint(resume: Union[str, Path]) -> tuple:
    """``(path, payload)`` of the checkpoint ``--resume`` names (a file, or a folder holding ``checkpoint.pt``)."""
    path = Path(resume)
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.is_file():
        raise FileNotFoundError(f"--resume {path}: no such checkpoint file")
    return path, load_checkpoint(path)


def _changed_keys(old: Any, new: Any, place: str = "") -> List[str]:
    if isinstance(old, dict) and isinstance(new, dict):
        changed = []
        for key in sorted(set(old) | set(new), key=str):
            changed += _changed_keys(old.get(key), new.get(key), f"{place}.{key}" if place else str(key))
        return changed
    return [] if old == new else [place]
