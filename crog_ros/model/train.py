"""`crog train`: the one-command recipe that trains a CROG preset from scratch.

    crog train --preset crog-cpu --data DIR --out RUN

runs the preset's whole recipe (``RecipeConfig``) and writes ``RUN/model.pt``, the deployable
checkpoint (network + object selector + training vocabulary):

1. **network**: Adam, weight decay 0, two parameter groups (``backbone.*`` except positional
   embeddings at ``lr * backbone_lr_mult``, the rest at ``lr``), linear warm-up, step decay
   x``lr_decay`` at the milestone epochs (MultiStepLR's closed form, per step), colour jitter,
   text augmentation with the unknown token (``word_dropout``, ``word_insert``; vocab.py),
   validation every epoch on ``val_samples`` expressions; ``best.pt`` = best validation J@1
   (ties by mIoU; float16 weights), ``last.pt`` = resumable (float32 + optimizer state);
2. **selector** (``selector_epochs`` > 0): the object selector fitted on the frozen best network
   (fit_selector.py), written with it to ``model.pt``.

``recipe.time_budget_min`` (crog-cpu: 92): after every epoch the remaining budget is compared with
the measured epoch time; when the planned epochs do not fit, the epoch count shrinks and the
milestones scale with it, so the LR decay still happens; when later epochs run faster, the count
grows back towards the plan until the first milestone has passed. ``--resume`` continues an
interrupted run where it stopped (mid-recipe: the optimizer state, the per-epoch data order and the
stage carry over). Training is deterministic for a seed on one device and thread count. Every
stage, its settings and results are recorded in the checkpoints (``train_state``, ``data_recipe``).
AMP on CUDA, DistributedDataParallel under ``torchrun`` (gloo on CPU, nccl on CUDA). Logs
``log.csv`` and ``curves.png`` in the run folder.
"""
from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import os
import random
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist

from .checkpoint import load_checkpoint, load_weights_strict, save_checkpoint, update_checkpoint
from .config import CROGConfig, apply_overrides
from .crog import CROG, count_parameters
from .datasets import (
    catalog_for,
    catalog_object_names,
    catalog_object_words,
    data_recipe,
    fit_context_classes,
    open_split,
)
from .language_prior import prior_for, shared_vectors
from .loss import crog_loss
from .presets import DEFAULT_PRESET, get_preset, preset_names
from .transforms import (
    CROGTrainDataset,
    SceneBatchSampler,
    color_jitter,
    dequantize_targets,
    normalize_batch,
)
from .vocab import Vocabulary, augment_tokens

log = logging.getLogger("crog.train")


# --------------------------------------------------------------------------------------------
# distributed helpers
class Dist:
    def __init__(self, device_arg: str):
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        want_cuda = device_arg.startswith("cuda") or (device_arg == "auto"
                                                      and torch.cuda.is_available())
        if want_cuda and not torch.cuda.is_available():
            raise ValueError("--device cuda requested but CUDA is not available")
        if want_cuda:
            idx = self.local_rank if self.world > 1 else (
                int(device_arg.split(":")[1]) if ":" in device_arg else 0)
            self.device = torch.device("cuda", idx)
            torch.cuda.set_device(self.device)
        else:
            self.device = torch.device("cpu")
        self.enabled = self.world > 1
        if self.enabled and not dist.is_initialized():
            dist.init_process_group("nccl" if self.device.type == "cuda" else "gloo")

    @property
    def main(self) -> bool:
        return self.rank == 0

    def barrier(self):
        if self.enabled:
            dist.barrier()

    def broadcast_obj(self, obj):
        if not self.enabled:
            return obj
        box = [obj]
        dist.broadcast_object_list(box, src=0)
        return box[0]

    def mean(self, values: list[float]) -> list[float]:
        if not self.enabled:
            return values
        t = torch.tensor(values, dtype=torch.float64)
        dist.all_reduce(t)
        return (t / self.world).tolist()

    def close(self):
        if self.enabled and dist.is_initialized():
            dist.destroy_process_group()


# --------------------------------------------------------------------------------------------
def lr_factor(epoch: int, step_in_epoch: int, steps_per_epoch: int, milestones, decay: float,
              warmup_steps: int) -> float:
    """MultiStepLR closed form (decay ** #milestones <= epoch) x linear warm-up."""
    f = decay ** sum(1 for m in milestones if epoch >= m)
    gstep = epoch * steps_per_epoch + step_in_epoch
    if warmup_steps > 0 and gstep < warmup_steps:
        f *= (gstep + 1) / warmup_steps
    return f


def cpu_has_native_bf16() -> bool:
    """True where oneDNN runs bfloat16 in hardware (AVX-512 BF16 or AMX)."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)


def plot_curves(csv_path: Path, png_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(open(csv_path)))
    if not rows:
        return
    ep = [int(r["epoch"]) for r in rows]

    def col(k):
        return [float(r[k]) if r.get(k) not in (None, "") else np.nan for r in rows]

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for k in ("loss", "loss_mask", "loss_dice", "loss_qua", "loss_sin", "loss_cos", "loss_wid",
              "loss_aux"):
        if k in rows[0]:
            ax[0].plot(ep, col(k), marker=".", label=k)
    ax[0].set_xlabel("epoch")
    ax[0].set_ylabel("train loss")
    ax[0].set_yscale("log")
    ax[0].legend(fontsize=8)
    for k in ("val_miou", "val_j_at_1", "val_j_at_any", "val_pr50"):
        if k in rows[0]:
            ax[1].plot(ep, col(k), marker="o", label=k)
    ax[1].set_xlabel("epoch")
    ax[1].set_ylabel("validation (%)")
    ax[1].set_ylim(0, 100)
    ax[1].grid(alpha=0.3)
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png_path, dpi=90)
    plt.close(fig)


# --------------------------------------------------------------------------------------------
def train(cfg: CROGConfig, train_ds: CROGTrainDataset, val_ds: CROGTrainDataset | None,
          out: Path, *, seed: int = 0, resume=None, workers: int = 0, device: str = "cpu",
          clip_weights: str | None = None, data: str | None = None, version: str = "multiple",
          cache_dir=None, max_steps: int | None = None, progress: bool = True,
          export: str | None = None, threads: int | None = None, init: str | None = None,
          ) -> dict:
    """Run the recipe of ``cfg.recipe``; returns the final summary dict.
    ``recipe.batch_size`` is the TOTAL batch over processes. ``data`` (the dataset root) is
    needed for the selector stage and is recorded in the checkpoints."""
    t_start = time.time()
    rc = cfg.recipe
    D = Dist(device)
    if threads:
        torch.set_num_threads(threads)
    out = Path(out)
    if D.main:
        out.mkdir(parents=True, exist_ok=True)
    D.barrier()
    seed_everything(seed + D.rank)
    if rc.batch_size % D.world:
        raise ValueError(f"recipe.batch_size {rc.batch_size} is not divisible by {D.world} "
                         "processes")
    per_rank = rc.batch_size // D.world
    if per_rank < 2:
        raise ValueError("need at least 2 samples per process (BatchNorm)")
    if cfg.loss.aux_weight > 0 and not cfg.model.has_category:
        raise ValueError("loss.aux_weight > 0 needs model.category_classes sized from the data "
                         "(fit_context_classes) or set explicitly")
    warmup_steps = rc.warmup_steps if rc.warmup_steps >= 0 else (
        0 if cfg.model.use_pretrained_clip else 200)
    torch.manual_seed(seed)  # identical initial weights on every rank
    model = CROG(cfg)
    if cfg.model.use_pretrained_clip and not resume:
        if not clip_weights:
            raise ValueError(f"preset {cfg.name!r} starts from CLIP weights: pass --clip-weights "
                             "RN50.pt, or --random-init for the w/o-CLIP setting")
        from .clip import load_clip_weights

        clip_report = load_clip_weights(model, clip_weights, prefix="backbone.")
        if D.main:
            print(clip_report.summary(), file=sys.stderr)
        if clip_report.mismatched or clip_report.unexpected:
            raise ValueError("CLIP weights do not fit the preset:\n" + clip_report.summary())
    if init and not resume:
        ck = load_checkpoint(init, map_location="cpu", expect_preset=cfg.name)
        new = load_weights_strict(model, ck["state_dict"], source=str(init),
                                  new_ok=("context.", "proj.prior.", "proj.context."))
        if D.main:
            print(f"initialised from {init} (its object selector, if any, is not used: the "
                  "recipe fits a new one)" + (f"; {len(new)} new tensors (add-on heads)"
                                              if new else ""), file=sys.stderr)
    seed_everything(seed + D.rank)
    model.to(D.device)
    use_amp = D.device.type == "cuda"
    wants_bf16 = rc.cpu_bf16 and D.device.type == "cpu"
    cpu_bf16 = wants_bf16 and cpu_has_native_bf16()
    if wants_bf16 and not cpu_bf16 and D.main:
        log.warning("recipe.cpu_bf16: this CPU has no native bfloat16; training in float32")
    if D.enabled and D.device.type == "cuda":
        model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
    net = model
    if D.enabled:
        net = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[D.device.index] if D.device.type == "cuda" else None)
    groups = model.param_groups(rc.lr, rc.backbone_lr_mult)
    base_lrs = [g["lr"] for g in groups]
    # fused: one kernel over all parameters (the 49k-row token table makes the loop-over-
    # tensors step a tenth of a CPU step)
    opt = torch.optim.Adam(groups, lr=rc.lr, weight_decay=rc.weight_decay, fused=True)
    scaler = torch.amp.GradScaler("cuda", enabled=use_amp)
    vocabulary = Vocabulary.from_tokens(train_ds.tokens)
    catalog = catalog_for(data)
    if cfg.model.language_prior:  # every sentence's vector before the clock starts
        shared_vectors().warm(list(train_ds.sentences)
                              + (list(val_ds.sentences) if val_ds is not None else []),
                              progress=progress and D.main)

    common = dict(num_workers=workers, collate_fn=CROGTrainDataset.collate,
                  persistent_workers=workers > 0, pin_memory=D.device.type == "cuda")
    if rc.per_image > 1:
        sampler = SceneBatchSampler(train_ds.image_of, per_rank, rc.per_image, seed=seed,
                                    rank=D.rank, world=D.world)
        loader = torch.utils.data.DataLoader(train_ds, batch_sampler=sampler, **common)
    else:
        sampler = torch.utils.data.distributed.DistributedSampler(
            train_ds, num_replicas=D.world, rank=D.rank, shuffle=True, seed=seed,
            drop_last=True)
        loader = torch.utils.data.DataLoader(train_ds, batch_size=per_rank, sampler=sampler,
                                             drop_last=True, **common)
    steps_per_epoch = len(loader)
    if steps_per_epoch == 0:
        raise ValueError(
            f"training set of {len(train_ds)} samples is smaller than one batch of {per_rank}"
            + (f" with {rc.per_image} expressions per image (a subset may hold one per scene:"
               " pass --per-image 1)" if rc.per_image > 1 else ""))
    milestones = [int(m) for m in rc.milestones]
    state = {"epoch": 0, "global_step": 0, "best": None, "best_epoch": None, "history": [],
             "epochs": int(rc.epochs), "milestones": milestones, "elapsed_s": 0.0,
             "orig_epochs": int(rc.epochs), "orig_milestones": milestones,
             "stage": "network", "selector": None}
    if resume:
        rpath = out / "last.pt" if str(resume) == "auto" else Path(resume)
        ck = load_checkpoint(rpath, map_location="cpu", expect_preset=cfg.name)
        load_weights_strict(model, ck["state_dict"], source=str(rpath))
        if "optimizer" in ck:
            opt.load_state_dict(ck["optimizer"])
        saved = ck.get("train_state") or {}
        state.update(saved)
        if saved.get("orig_epochs") != int(rc.epochs) or \
                saved.get("orig_milestones") != milestones:
            # a new schedule was asked for: use it (otherwise keep a time-budget-adapted one)
            state.update(epochs=int(rc.epochs), milestones=milestones,
                         orig_epochs=int(rc.epochs), orig_milestones=milestones)
        if D.main:
            print(f"resumed from {rpath} at epoch {state['epoch']} (stage {state['stage']})",
                  file=sys.stderr)
    # one generator per random stream, so that a change to one leaves the others alone
    gen = torch.Generator().manual_seed(seed * 1000 + D.rank)
    text_gen = torch.Generator().manual_seed(seed * 1000 + 500 + D.rank)

    csv_path = out / "log.csv"
    fields = ["epoch", "steps", "lr", "loss", "loss_mask", "loss_dice", "loss_qua", "loss_sin",
              "loss_cos", "loss_wid", "loss_aux", "val_miou", "val_pr50", "val_pr70", "val_pr90",
              "val_j_at_1", "val_j_at_any", "epoch_s", "samples_per_s", "elapsed_min"]
    if D.main and not (resume and csv_path.is_file()):
        with open(csv_path, "w", newline="") as fh:
            csv.DictWriter(fh, fieldnames=fields).writeheader()
    if D.main:
        n_params = count_parameters(model)
        print(f"preset {cfg.name}: {n_params / 1e6:.2f} M parameters, {len(train_ds)} train "
              f"samples, vocabulary {len(vocabulary)} tokens, {steps_per_epoch} steps/epoch x "
              f"{D.world} process(es) x batch {per_rank}, device {D.device}"
              + (", bf16 autocast" if cpu_bf16 else ""), file=sys.stderr)
        (out / "config.json").write_text(json.dumps(
            {"config": cfg.to_dict(), "seed": seed, "world_size": D.world,
             "data": data_recipe(data) if data else {}, "argv": sys.argv}, indent=2))

    recipe = {"data": data_recipe(data) if data else {}, "seed": seed, "world_size": D.world,
              "warmup_steps": warmup_steps, "train_samples": len(train_ds),
              "val_samples": len(val_ds) if val_ds is not None else 0,
              "precision": "bf16 autocast" if cpu_bf16 else ("amp" if use_amp else "float32"),
              "command": " ".join(sys.argv), "stages": ["network"] + (
                  ["selector"] if rc.selector_epochs > 0 else [])}
    ckpt_extra = dict(vocabulary=vocabulary, object_words=catalog_object_words(catalog),
                      object_names=catalog_object_names(catalog, instances=False))
    prior_elapsed = float(state.get("elapsed_s", 0.0))
    t_run = time.time()
    stop = out_of_time = False
    epoch = int(state["epoch"])
    while state["stage"] == "network" and epoch < state["epochs"] and not stop:
        net.train()
        sampler.set_epoch(epoch)
        t_ep = time.time()
        sums = {}
        nsteps = 0
        it = loader
        bar = None
        if progress and D.main:
            from tqdm import tqdm

            bar = it = tqdm(loader, desc=f"epoch {epoch + 1}/{state['epochs']}", unit="step",
                            leave=False, dynamic_ncols=True)
        for step, batch in enumerate(it):
            f = lr_factor(epoch, step, steps_per_epoch, state["milestones"], rc.lr_decay,
                          warmup_steps)
            for g, base in zip(opt.param_groups, base_lrs, strict=True):
                g["lr"] = base * f
            img = batch["image"]
            if rc.augment:
                img = color_jitter(img, gen)
            img = normalize_batch(img.to(D.device, non_blocking=True))
            toks = augment_tokens(batch["tokens"], text_gen, rc.word_dropout, rc.word_insert)
            toks = toks.to(D.device, non_blocking=True)
            tg = dequantize_targets(batch["targets"].to(D.device, non_blocking=True))
            for key in ("semantic", "target_class", "anchor_class", "instances",
                        "target_instance"):
                tg[key] = batch[key].to(D.device, non_blocking=True)
            # the sentence as written: word dropout and insertion change only the tokens
            prior = prior_for(model, batch["sentence"], D.device)
            with torch.autocast(D.device.type, enabled=use_amp or cpu_bf16,
                                dtype=torch.bfloat16 if cpu_bf16 else None):
                outputs = net(img, toks, batch["image_index"].to(D.device), prior)
            if cpu_bf16:
                outputs = {k: v.float() for k, v in outputs.items()}
            loss, parts = crog_loss(outputs, tg, cfg)
            opt.zero_grad(set_to_none=True)
            scaler.scale(loss).backward()
            if rc.grad_clip > 0:
                scaler.unscale_(opt)
                torch.nn.utils.clip_grad_norm_(model.parameters(), rc.grad_clip)
            scaler.step(opt)
            scaler.update()
            lv = float(loss.detach())
            if not math.isfinite(lv):
                raise FloatingPointError(f"non-finite loss at epoch {epoch + 1} step {step}")
            sums["loss"] = sums.get("loss", 0.0) + lv
            for k, v in parts.items():
                sums["loss_" + k] = sums.get("loss_" + k, 0.0) + v
            nsteps += 1
            state["global_step"] += 1
            if bar is not None and step % 5 == 0:
                bar.set_postfix(loss=f"{sums['loss'] / nsteps:.4f}", lr=f"{base_lrs[-1] * f:.1e}")
            if max_steps is not None and state["global_step"] >= max_steps:
                stop = True
                break
            if rc.time_budget_min > 0 and step % 10 == 9:
                spent = prior_elapsed + time.time() - t_run
                hard = D.broadcast_obj(spent > rc.time_budget_min * 60 * 1.02)
                if hard:
                    stop = out_of_time = True
                    break
        if bar is not None:
            bar.close()
        ep_s = time.time() - t_ep
        keys = sorted(sums)
        means = D.mean([sums[k] / max(nsteps, 1) for k in keys])
        row = {k: round(v, 6) for k, v in zip(keys, means, strict=True)}
        row.update(epoch=epoch + 1, steps=nsteps, lr=base_lrs[-1] * f, epoch_s=round(ep_s, 1),
                   samples_per_s=round(nsteps * rc.batch_size / max(ep_s, 1e-9), 2))
        state["epoch"] = epoch + 1
        state["elapsed_s"] = prior_elapsed + time.time() - t_run
        row["elapsed_min"] = round(state["elapsed_s"] / 60, 2)
        val = None
        if D.main and val_ds is not None and len(val_ds):
            from .evaluate import evaluate_dataset

            val, _ = evaluate_dataset(model, cfg, val_ds, batch_size=max(per_rank, 8),
                                      device=D.device, amp=use_amp, vocabulary=vocabulary)
            row.update(val_miou=val["miou"], val_pr50=val["precision"]["0.5"],
                       val_pr70=val["precision"]["0.7"], val_pr90=val["precision"]["0.9"],
                       val_j_at_1=val["j_at_1"], val_j_at_any=val["j_at_any"])
        if D.main:
            score = None
            if val is not None:
                score = ((val["j_at_1"] if val["j_at_1"] is not None else -1.0), val["miou"])
            is_best = score is not None and (state["best"] is None
                                             or tuple(score) > tuple(state["best"]))
            if val is None:
                is_best = True  # no validation split: keep the latest as "best"
            state["history"].append(row)
            metrics = {"val": val, "epoch": epoch + 1}
            if is_best:
                state["best"] = list(score) if score is not None else None
                state["best_epoch"] = epoch + 1
                save_checkpoint(out / "best.pt", model, cfg, data_recipe=recipe, metrics=metrics,
                                epoch=epoch + 1, half=True, **ckpt_extra)
            save_checkpoint(out / "last.pt", model, cfg, data_recipe=recipe, metrics=metrics,
                            epoch=epoch + 1, optimizer=opt, train_state=state, **ckpt_extra)
            with open(csv_path, "a", newline="") as fh:
                csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore").writerow(row)
            try:
                plot_curves(csv_path, out / "curves.png")
            except Exception as err:  # noqa: BLE001 - a plot must never stop training
                log.warning("could not plot curves: %s", err)
            msg = (f"epoch {epoch + 1}/{state['epochs']}: loss {row.get('loss', 0):.4f} "
                   f"({row['samples_per_s']:.1f} samples/s, {ep_s / 60:.1f} min)")
            if val is not None:
                msg += (f" | val mIoU {val['miou']:.1f} J@1 {_f(val['j_at_1'])} J@Any "
                        f"{_f(val['j_at_any'])}{' *best*' if is_best else ''}")
            print(msg, file=sys.stderr, flush=True)
            if rc.time_budget_min > 0 and not stop:
                _fit_budget(state, rc.time_budget_min, ep_s)
        sched = D.broadcast_obj((state["epochs"], state["milestones"], stop, state["stage"]))
        state["epochs"], state["milestones"], stop, state["stage"] = (
            sched[0], list(sched[1]), sched[2], sched[3])
        epoch = state["epoch"]

    summary = {"epochs_done": state["epoch"], "best_epoch": state["best_epoch"],
               "minutes": round((time.time() - t_start) / 60, 2), "out": str(out)}
    if D.enabled:  # every rank reports; DDP must have kept the parameters identical
        with torch.no_grad():
            check = sum(float(p.detach().double().sum()) * (i + 1)
                        for i, p in enumerate(model.parameters()))
        mine = {"rank": D.rank, "pid": os.getpid(), "steps": state["global_step"],
                "param_checksum": check}
        ranks = [None] * D.world
        dist.all_gather_object(ranks, mine)
        summary["ranks"] = ranks
        summary["in_sync"] = len({r["param_checksum"] for r in ranks}) == 1
    if state["stage"] == "network" and (state["epoch"] >= state["epochs"] or out_of_time):
        state["stage"] = "selector" if rc.selector_epochs > 0 else "done"
    if D.main:
        final = out / "best.pt"
        if state["stage"] == "selector":
            final = _selector_stage(cfg, out, state, recipe, data, version, cache_dir, seed,
                                    progress, ckpt_extra)
        elif state["stage"] == "done" and (out / "model.pt").is_file():
            final = out / "model.pt"
        elif state["stage"] == "done" and final.is_file():
            shutil.copyfile(final, out / "model.pt")
            final = out / "model.pt"
        hist = {r["epoch"]: r for r in state["history"]}
        summary.update(best_val=hist.get(state["best_epoch"]), world_size=D.world,
                       stage=state["stage"], selector=state.get("selector"),
                       model=str(final) if final.is_file() else None)
        if export and final.is_file():
            Path(export).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(final, export)
            summary["exported"] = str(export)
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
        print(json.dumps(summary, indent=2))
    D.barrier()
    D.close()
    return summary


def _fit_budget(state: dict, budget_min: float, epoch_s: float) -> None:
    """Fit the planned epochs to the remaining time budget, the milestones scaled with them:
    fewer when they do not fit; back up towards the recipe's plan when later epochs run
    faster, while no LR milestone has passed. One slow epoch (the machine shared for a
    while) must not cut the rest of the run for good: the estimate is the median epoch so far,
    or the last one when that is slower, with the measured overhead between epochs."""
    times = [float(r["epoch_s"]) for r in state["history"] if "epoch_s" in r] or [epoch_s]
    overhead = state["elapsed_s"] / max(sum(times), 1e-9)
    per_epoch = max(float(np.median(times)), float(epoch_s)) * max(overhead, 1.0)
    remaining = budget_min * 60 - state["elapsed_s"]
    fit = min(state["epoch"] + int(remaining // per_epoch), state["orig_epochs"])
    passed = any(state["epoch"] >= m for m in state["milestones"])
    if fit < state["epochs"] or (fit > state["epochs"] and not passed):
        new_total = max(fit, state["epoch"])
        scale = new_total / state["orig_epochs"]
        state["milestones"] = sorted({max(1, int(round(m * scale)))
                                      for m in state["orig_milestones"]})
        print(f"time budget: {state['epochs']} -> {new_total} epochs, milestones "
              f"{state['milestones']}", file=sys.stderr)
        state["epochs"] = new_total


def _selector_stage(cfg: CROGConfig, out: Path, state: dict, recipe: dict, data, version,
                    cache_dir, seed: int, progress: bool, ckpt_extra: dict) -> Path:
    """Recipe stage 2: the object selector on the frozen best network -> RUN/model.pt."""
    from .checkpoint import model_from_checkpoint
    from .fit_selector import fit_object_selector

    if data is None:
        raise ValueError("the selector stage needs the dataset root (data=...)")
    t0 = time.time()
    net, _, best = model_from_checkpoint(out / "best.pt")
    selector, info = fit_object_selector(
        net, cfg, data, version, ckpt_extra["vocabulary"], epochs=cfg.recipe.selector_epochs,
        lr=cfg.recipe.selector_lr, seed=seed, cache_dir=cache_dir, progress=progress,
        object_words=ckpt_extra.get("object_words"))
    info["minutes"] = round((time.time() - t0) / 60, 2)
    info["network_epoch"] = best.get("epoch")
    state.update(stage="done", selector={k: v for k, v in info.items() if k != "history"})
    final_cfg = cfg.replace(decode__object_selector=True,
                     decode__detect_ambiguity=info["train_ambiguous"] > 0,
                     decode__ambiguity_ratio=info["ambiguity_ratio"])
    metrics = {**(best.get("metrics") or {}), "selector_val": info["val"],
               "selector_history": info["history"]}
    path = save_checkpoint(out / "model.pt", net, final_cfg, data_recipe=recipe,
                           metrics=metrics, epoch=best.get("epoch"), half=True,
                           selector=selector, train_state=state, **ckpt_extra)
    # last.pt records that the recipe is complete, so --resume does nothing more
    update_checkpoint(out / "last.pt", train_state=state)
    print(f"selector: val accuracy {info['val']['all']['accuracy']} % "
          f"({info['minutes']:.1f} min) -> {path}", file=sys.stderr)
    return path


def _f(v):
    return "-" if v is None else f"{v:.1f}"


# --------------------------------------------------------------------------------------------
# shortcut flags -> the dotted override they stand for
SHORTCUTS = {"epochs": "recipe.epochs", "batch_size": "recipe.batch_size", "lr": "recipe.lr",
             "milestones": "recipe.milestones", "per_image": "recipe.per_image",
             "time_budget_min": "recipe.time_budget_min", "val_samples": "recipe.val_samples",
             "warmup_steps": "recipe.warmup_steps", "aux_weight": "loss.aux_weight"}
SWITCHES = {"random_init": ("model.use_pretrained_clip", False),
            "no_decoder": ("model.use_decoder", False), "no_grasp": ("model.use_grasp", False),
            "no_augment": ("recipe.augment", False), "no_selector": ("recipe.selector_epochs", 0)}


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("train", help="train a CROG preset by its recipe (CPU, CUDA, "
                              "torchrun DDP)", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="OCID-VLG-format dataset root")
    p.add_argument("--version", default="multiple")
    p.add_argument("--preset", default=DEFAULT_PRESET, choices=preset_names())
    p.add_argument("--out", required=True, help="run folder (model.pt, best.pt, last.pt, "
                   "log.csv, curves.png)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="override any config field, e.g. loss.aux_weight=0, "
                        "model.spatial_prior=false, recipe.epochs=2 (repeatable; sections: "
                        "model, loss, decode, recipe)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resume", nargs="?", const="auto", default=None,
                   help="continue an interrupted run from RUN/last.pt (or the given file)")
    g = p.add_argument_group("shortcuts for common overrides")
    g.add_argument("--epochs", type=int, help="= --set recipe.epochs=N")
    g.add_argument("--batch-size", type=int, help="total over all processes (recipe.batch_size)")
    g.add_argument("--lr", type=float, help="recipe.lr")
    g.add_argument("--milestones", type=int, nargs="*", help="recipe.milestones")
    g.add_argument("--per-image", type=int, help="expressions of one image per batch "
                   "(recipe.per_image)")
    g.add_argument("--time-budget-min", type=float, help="recipe.time_budget_min (0 = none)")
    g.add_argument("--val-samples", type=int, help="recipe.val_samples (0 = no validation)")
    g.add_argument("--warmup-steps", type=int, help="recipe.warmup_steps")
    g.add_argument("--aux-weight", type=float, help="loss.aux_weight")
    g.add_argument("--random-init", action="store_true", help="model.use_pretrained_clip=false")
    g.add_argument("--no-decoder", action="store_true", help="ablation: model.use_decoder=false")
    g.add_argument("--no-grasp", action="store_true", help="ablation: model.use_grasp=false")
    g.add_argument("--no-augment", action="store_true", help="recipe.augment=false")
    g.add_argument("--no-selector", action="store_true", help="recipe.selector_epochs=0")
    r = p.add_argument_group("running")
    r.add_argument("--init", default=None, metavar="CKPT",
                   help="start from this checkpoint's network weights (same preset; new add-on "
                        "heads keep their initialisation) instead of random init; not the "
                        "recipe, for fine-tuning")
    r.add_argument("--workers", type=int, default=0)
    r.add_argument("--device", default="auto", help="auto | cpu | cuda[:N]")
    r.add_argument("--threads", type=int, default=None, help="torch.set_num_threads per process")
    r.add_argument("--clip-weights", default=None, help="local OpenAI RN50.pt (crog-r50)")
    r.add_argument("--train-samples", type=int, default=None, help="use a subset of train")
    r.add_argument("--max-steps", type=int, default=None,
                   help="stop after N optimizer steps (tests; the recipe is not completed)")
    r.add_argument("--cache-dir", default=None, help="preprocessing cache (default DATA/"
                   ".crog_cache)")
    r.add_argument("--export", default=None, help="copy RUN/model.pt here at the end (e.g. "
                   "models/crog_cpu_default.pt)")
    r.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run)
    return p


def config_from_args(args) -> CROGConfig:
    """The preset with the shortcut flags and ``--set`` overrides applied (validated once)."""
    overrides = {dotted: getattr(args, flag) for flag, dotted in SHORTCUTS.items()
                 if getattr(args, flag, None) is not None}
    if "recipe.milestones" in overrides:
        overrides["recipe.milestones"] = tuple(overrides["recipe.milestones"])
    overrides.update({dotted: value for flag, (dotted, value) in SWITCHES.items()
                      if getattr(args, flag, False)})
    cfg = get_preset(args.preset, overrides)
    return apply_overrides(cfg, args.set) if args.set else cfg


def run(args) -> int:
    cfg = config_from_args(args)
    rank = int(os.environ.get("RANK", "0"))
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and args.threads is None:
        torch.set_num_threads(max(1, (os.cpu_count() or 2) // world))
    # rank 0 builds the preprocessing caches, the others read them afterwards
    build = rank == 0
    if world > 1 and not dist.is_initialized():
        Dist(args.device)
    train_ds = val_ds = None
    for turn in ((True,) if world == 1 else (True, False)):
        if (build and turn) or (not build and not turn):
            train_ds = open_split(args.data, "train", args.version, cfg,
                                  max_samples=args.train_samples, cache_dir=args.cache_dir,
                                  progress=rank == 0 and not args.no_progress)
            if cfg.recipe.val_samples:
                val_ds = open_split(args.data, "val", args.version, cfg, keep_eval=True,
                                    max_samples=cfg.recipe.val_samples,
                                    cache_dir=args.cache_dir,
                                    progress=rank == 0 and not args.no_progress)
        if world > 1:
            dist.barrier()
    cfg = fit_context_classes(cfg, args.data, train_ds)
    train(cfg, train_ds, val_ds, Path(args.out), seed=args.seed, resume=args.resume,
          workers=args.workers, device=args.device, clip_weights=args.clip_weights,
          data=args.data, version=args.version, cache_dir=args.cache_dir,
          max_steps=args.max_steps, progress=not args.no_progress, export=args.export,
          threads=args.threads, init=args.init)
    return 0
