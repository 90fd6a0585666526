"""`crog train`: train a CROG preset on an OCID-VLG-format dataset.

Recipe (paper, reference §7.1): Adam, weight decay 0, two parameter groups (``backbone.*`` except
positional embeddings at ``lr * backbone_lr_mult``, the rest at ``lr``), step decay x``lr_decay``
at the milestone epochs (MultiStepLR's closed form, evaluated per step so that an optional linear
warm-up can be layered on top), seeded, checkpoint every epoch (``last.pt``, resumable with
``--resume``), best model by validation J@1 (``best.pt``, float16 weights, no optimizer state:
the form that ships), AMP on CUDA, DistributedDataParallel under ``torchrun`` (gloo on CPU, nccl
on CUDA). Logs ``log.csv`` and ``curves.png`` in the run folder.

``--time-budget-min``: after every epoch the remaining budget is compared with the measured epoch
time; if the planned epochs do not fit, the epoch count is reduced and the milestones are scaled
with it, so the LR decay still happens before the budget runs out.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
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

from .checkpoint import load_checkpoint, load_weights_strict, save_checkpoint
from .crog import CROG, count_parameters
from .presets import DEFAULT_PRESET, CROGConfig, get_preset, parse_setting, preset_names
from .transforms import (
    CROGTrainDataset,
    SceneBatchSampler,
    color_jitter,
    dequantize_targets,
    normalize_batch,
)

log = logging.getLogger("crog.train")


# --------------------------------------------------------------------------------------------
# data
def _split_file(root: Path, version: str, split: str) -> Path:
    return root / "refer" / version / f"{split}_expressions.json"


def open_split(data, split: str, version: str, cfg: CROGConfig, keep_eval: bool = False,
               max_samples: int | None = None, cache_dir=None, progress: bool = True,
               return_base: bool = False, build: bool = True):
    """OCIDVLGDataset(data, split, version) -> CROGTrainDataset for ``cfg`` (npz-cached)."""
    from crog_ros.data.ocid import OCIDVLGDataset

    root = Path(data).resolve()
    try:
        base = OCIDVLGDataset(str(root), split, version, with_depth=False, with_semantic=True)
    except TypeError:  # a loader without the flags
        base = OCIDVLGDataset(str(root), split, version)
    n = len(base)
    indices = None
    if max_samples is not None and max_samples < n:
        indices = np.unique(np.linspace(0, n - 1, max_samples).round().astype(np.int64))
    sf = _split_file(root, version, split)
    stamp = f"{sf.stat().st_size}:{sf.stat().st_mtime_ns}" if sf.is_file() else str(n)
    cache_key = f"{root}|{version}|{split}|{n}|{stamp}"
    cache_file = None
    cdir = Path(cache_dir) if cache_dir else root / ".crog_cache"
    try:
        cdir.mkdir(parents=True, exist_ok=True)
        tag = "eval" if keep_eval else "train"
        sub = "all" if indices is None else f"sub{len(indices)}"
        cache_file = cdir / f"{version}_{split}_{cfg.input_size}_{cfg.word_len}_{tag}_{sub}.npz"
    except OSError:
        log.warning("cache folder %s not writable; preprocessing in memory only", cdir)
    if not build and cache_file is not None and not cache_file.is_file():
        raise FileNotFoundError(cache_file)
    ds = CROGTrainDataset(base, cfg.input_size, cfg.word_len, keep_eval=keep_eval,
                          cache_file=cache_file, cache_key=cache_key, indices=indices,
                          progress=progress)
    return (ds, base) if return_base else ds


def fit_aux_classes(cfg: CROGConfig, data, train_ds: CROGTrainDataset) -> CROGConfig:
    """Size the auxiliary category heads from the dataset's class dictionary (aux_classes 0),
    or check that a fixed size holds every category id of the training data."""
    if cfg.aux_weight <= 0:
        return cfg
    from crog_ros.data.ocid import IGNORE_CLASS, load_class_dict

    classes = load_class_dict(data)
    sizes = {"aux_classes": (cfg.aux_classes or len(classes.cnames), "category",
                             (train_ds.semantic, train_ds.target_class, train_ds.anchor_class))}
    if cfg.instance_prior:
        sizes["aux_instances"] = (cfg.aux_instances or len(classes.subnames), "instance",
                                  (train_ds.instances, train_ds.target_instance))
    for field_name, (n, kind, arrays) in sizes.items():
        ids = np.concatenate([a.reshape(-1) for a in arrays])
        ids = ids[ids != IGNORE_CLASS]
        if ids.size == 0:
            log.warning("aux_weight > 0 but the training data has no object %s ids: the "
                        "auxiliary loss adds nothing for them", kind)
        elif int(ids.max()) >= n:
            raise ValueError(f"{kind} id {int(ids.max())} in the training data does not fit "
                             f"{field_name}={n}")
    return dataclasses.replace(cfg, **{k: int(v[0]) for k, v in sizes.items()}).validate()


def data_recipe(data) -> dict:
    """What the checkpoint records about its training data."""
    root = Path(data).resolve()
    rec = {"root": str(root)}
    for name in ("dataset_card.json", "recipe.json", "meta.json"):
        f = root / name
        if f.is_file():
            try:
                rec[name] = json.loads(f.read_text())
            except (OSError, ValueError):
                pass
    return rec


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
          out: Path, *, epochs: int, batch_size: int, seed: int = 0, resume=None,
          time_budget_min: float | None = None, workers: int = 0, device: str = "cpu",
          clip_weights: str | None = None, warmup_steps: int = 0, augment: bool = True,
          data_info: dict | None = None, max_steps: int | None = None, progress: bool = True,
          export: str | None = None, threads: int | None = None, init: str | None = None,
          ) -> dict:
    """Train; returns the final summary dict. ``batch_size`` is the TOTAL batch over processes."""
    t_start = time.time()
    D = Dist(device)
    if threads:
        torch.set_num_threads(threads)
    out = Path(out)
    if D.main:
        out.mkdir(parents=True, exist_ok=True)
    D.barrier()
    seed_everything(seed + D.rank)
    if batch_size % D.world:
        raise ValueError(f"--batch-size {batch_size} is not divisible by {D.world} processes")
    per_rank = batch_size // D.world
    if per_rank < 2:
        raise ValueError("need at least 2 samples per process (BatchNorm)")

    if cfg.aux_weight > 0 and cfg.aux_classes < 2:
        raise ValueError("aux_weight > 0 needs aux_classes sized from the data "
                         "(fit_aux_classes) or set explicitly")
    if cfg.object_selector:
        raise ValueError("the object selector is not trained with the network: train without "
                         "it, then fit it on the result with `crog fit-selector`")
    torch.manual_seed(seed)  # identical initial weights on every rank
    model = CROG(cfg)
    clip_report = None
    if cfg.use_pretrained_clip and not resume:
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
        state = {k: v for k, v in ck["state_dict"].items() if not k.startswith("selector.")}
        if D.main and len(state) < len(ck["state_dict"]):
            print(f"{init}: its object selector is left out (it is fitted to one network; "
                  "refit it after training with `crog fit-selector`)", file=sys.stderr)
        new = load_weights_strict(model, state, source=str(init),
                                  new_ok=("aux.", "proj.prior.", "proj.context."))
        if D.main:
            print(f"initialised from {init}" + (f" ({len(new)} new tensors: auxiliary heads / "
                                                f"category prior)" if new else ""),
                  file=sys.stderr)
    seed_everything(seed + D.rank)
    model.to(D.device)
    use_amp = D.device.type == "cuda"
    if D.enabled and D.device.type == "cuda":
        model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
    net = model
    if D.enabled:
        net = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[D.device.index] if D.device.type == "cuda" else None)
    groups = model.param_groups(cfg.lr, cfg.backbone_lr_mult)
    base_lrs = [g["lr"] for g in groups]
    opt = torch.optim.Adam(groups, lr=cfg.lr, weight_decay=cfg.weight_decay)
    scaler = torch.amp.GradScaler("cuda", enabled=use_amp)

    common = dict(num_workers=workers, collate_fn=CROGTrainDataset.collate,
                  persistent_workers=workers > 0, pin_memory=D.device.type == "cuda")
    if cfg.per_image > 1:
        sampler = SceneBatchSampler(train_ds.image_of, per_rank, cfg.per_image, seed=seed,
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
            + (f" with {cfg.per_image} expressions per image (a subset may hold one per scene:"
               " pass --per-image 1)" if cfg.per_image > 1 else ""))
    milestones = [int(m) for m in cfg.milestones]
    state = {"epoch": 0, "global_step": 0, "best": None, "best_epoch": None, "history": [],
             "epochs": int(epochs), "milestones": milestones, "elapsed_s": 0.0,
             "orig_epochs": int(epochs), "orig_milestones": milestones}
    if resume:
        rpath = out / "last.pt" if str(resume) == "auto" else Path(resume)
        ck = load_checkpoint(rpath, map_location="cpu", expect_preset=cfg.name)
        load_weights_strict(model, ck["state_dict"], source=str(rpath))
        if "optimizer" in ck:
            opt.load_state_dict(ck["optimizer"])
        saved = ck.get("train_state") or {}
        state.update(saved)
        if saved.get("orig_epochs") != int(epochs) or saved.get("orig_milestones") != milestones:
            # a new schedule was asked for: use it (otherwise keep a time-budget-adapted one)
            state.update(epochs=int(epochs), milestones=milestones, orig_epochs=int(epochs),
                         orig_milestones=milestones)
        if D.main:
            print(f"resumed from {rpath} at epoch {state['epoch']}", file=sys.stderr)
    gen = torch.Generator().manual_seed(seed * 1000 + D.rank)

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
              f"samples, {steps_per_epoch} steps/epoch x {D.world} process(es) x batch "
              f"{per_rank}, device {D.device}", file=sys.stderr)
        (out / "config.json").write_text(json.dumps(
            {"preset": cfg.to_dict(), "epochs": epochs, "batch_size": batch_size, "seed": seed,
             "world_size": D.world, "warmup_steps": warmup_steps, "augment": augment,
             "time_budget_min": time_budget_min, "data": data_info or {},
             "argv": sys.argv}, indent=2))

    recipe = {"data": data_info or {}, "epochs": epochs, "batch_size": batch_size, "seed": seed,
              "world_size": D.world, "warmup_steps": warmup_steps, "augment": augment,
              "time_budget_min": time_budget_min, "train_samples": len(train_ds),
              "val_samples": len(val_ds) if val_ds is not None else 0,
              "command": " ".join(sys.argv)}
    prior_elapsed = float(state.get("elapsed_s", 0.0))
    t_run = time.time()
    stop = False
    epoch = int(state["epoch"])
    while epoch < state["epochs"] and not stop:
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
            f = lr_factor(epoch, step, steps_per_epoch, state["milestones"], cfg.lr_decay,
                          warmup_steps)
            for g, base in zip(opt.param_groups, base_lrs, strict=True):
                g["lr"] = base * f
            img = batch["image"]
            if augment:
                img = color_jitter(img, gen)
            img = normalize_batch(img.to(D.device, non_blocking=True))
            toks = batch["tokens"].to(D.device, non_blocking=True)
            tg = dequantize_targets(batch["targets"].to(D.device, non_blocking=True))
            tg["semantic"] = batch["semantic"].to(D.device, non_blocking=True)
            tg["target_class"] = batch["target_class"].to(D.device, non_blocking=True)
            for key in ("anchor_class", "instances", "target_instance"):
                tg[key] = batch[key].to(D.device, non_blocking=True)
            with torch.autocast(D.device.type, enabled=use_amp):
                outputs = net(img, toks, batch["image_index"].to(D.device))
            loss, parts = model.loss(outputs, tg)
            opt.zero_grad(set_to_none=True)
            scaler.scale(loss).backward()
            if cfg.grad_clip > 0:
                scaler.unscale_(opt)
                torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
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
            if time_budget_min is not None and step % 10 == 9:
                spent = prior_elapsed + time.time() - t_run
                hard = D.broadcast_obj(spent > time_budget_min * 60 * 1.02)
                if hard:
                    stop = True
                    break
        if bar is not None:
            bar.close()
        ep_s = time.time() - t_ep
        keys = sorted(sums)
        means = D.mean([sums[k] / max(nsteps, 1) for k in keys])
        row = {k: round(v, 6) for k, v in zip(keys, means, strict=True)}
        row.update(epoch=epoch + 1, steps=nsteps, lr=base_lrs[-1] * f, epoch_s=round(ep_s, 1),
                   samples_per_s=round(nsteps * batch_size / max(ep_s, 1e-9), 2))
        state["epoch"] = epoch + 1
        state["elapsed_s"] = prior_elapsed + time.time() - t_run
        row["elapsed_min"] = round(state["elapsed_s"] / 60, 2)
        val = None
        if D.main and val_ds is not None and len(val_ds):
            from .evaluate import evaluate_dataset

            val, _ = evaluate_dataset(model, cfg, val_ds, batch_size=max(per_rank, 8),
                                      device=D.device, amp=use_amp)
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
                                epoch=epoch + 1, half=True)
            save_checkpoint(out / "last.pt", model, cfg, data_recipe=recipe, metrics=metrics,
                            epoch=epoch + 1, optimizer=opt, train_state=state)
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
            # adapt the schedule to the time budget
            if time_budget_min is not None and not stop:
                per_epoch = state["elapsed_s"] / max(state["epoch"] - 0, 1)
                per_epoch = max(per_epoch, ep_s)
                remaining = time_budget_min * 60 - state["elapsed_s"]
                fit = state["epoch"] + int(remaining // per_epoch)
                if fit < state["epochs"]:
                    new_total = max(fit, state["epoch"])
                    scale = new_total / state["orig_epochs"]
                    state["milestones"] = sorted({max(1, int(round(m * scale)))
                                                  for m in state["orig_milestones"]})
                    print(f"time budget: {state['epochs']} -> {new_total} epochs, milestones "
                          f"{state['milestones']}", file=sys.stderr)
                    state["epochs"] = new_total
        sched = D.broadcast_obj((state["epochs"], state["milestones"], stop))
        state["epochs"], state["milestones"], stop = sched[0], list(sched[1]), sched[2]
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
    if D.main:
        hist = {r["epoch"]: r for r in state["history"]}
        summary["best_val"] = hist.get(state["best_epoch"])
        summary["world_size"] = D.world
        if export and (out / "best.pt").is_file():
            Path(export).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(out / "best.pt", export)
            summary["exported"] = str(export)
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
        print(json.dumps(summary, indent=2))
    D.barrier()
    D.close()
    return summary


def _f(v):
    return "-" if v is None else f"{v:.1f}"


# --------------------------------------------------------------------------------------------
def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("train", help="train a CROG preset (CPU, CUDA, torchrun DDP)",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="OCID-VLG-format dataset root")
    p.add_argument("--version", default="multiple")
    p.add_argument("--preset", default=DEFAULT_PRESET, choices=preset_names())
    p.add_argument("--epochs", type=int, default=None, help="default: the preset's")
    p.add_argument("--batch-size", type=int, default=None, help="total over all processes")
    p.add_argument("--lr", type=float, default=None)
    p.add_argument("--backbone-lr-mult", type=float, default=None,
                   help="backbone lr = lr x this (paper 0.1; crog-cpu uses 1.0: random init)")
    p.add_argument("--milestones", type=int, nargs="*", default=None)
    p.add_argument("--warmup-steps", type=int, default=None,
                   help="linear LR warm-up steps (default 0 for CLIP init, 200 for random init)")
    p.add_argument("--out", required=True, help="run folder (checkpoints, log.csv, curves.png)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--init", default=None, metavar="CKPT",
                   help="start from this checkpoint's weights (same preset; new auxiliary heads "
                        "keep their initialisation), with a fresh optimizer and schedule")
    p.add_argument("--resume", nargs="?", const="auto", default=None,
                   help="resume from RUN/last.pt (or the given checkpoint)")
    p.add_argument("--time-budget-min", type=float, default=None)
    p.add_argument("--workers", type=int, default=0)
    p.add_argument("--device", default="auto", help="auto | cpu | cuda[:N]")
    p.add_argument("--threads", type=int, default=None, help="torch.set_num_threads per process")
    p.add_argument("--clip-weights", default=None, help="local OpenAI RN50.pt (crog-r50)")
    p.add_argument("--random-init", action="store_true", help="do not load CLIP weights")
    p.add_argument("--no-decoder", action="store_true", help="ablation: no VL decoder")
    p.add_argument("--no-grasp", action="store_true", help="ablation: mask-only projector")
    p.add_argument("--no-augment", action="store_true", help="no colour jitter")
    p.add_argument("--per-image", type=int, default=None,
                   help="expressions of one image per batch (crog-cpu: 2; 1 = random batches)")
    p.add_argument("--aux-weight", type=float, default=None,
                   help="weight of the auxiliary category losses (0 = off; default: preset)")
    p.add_argument("--no-category-prior", action="store_true",
                   help="ablation: the auxiliary heads do not feed the projector")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a bool/int/float/str preset field, e.g. instance_prior=false "
                        "(repeatable)")
    p.add_argument("--train-samples", type=int, default=None, help="use a subset of train")
    p.add_argument("--val-samples", type=int, default=300,
                   help="validation subset size (evenly spaced; 0 = no validation)")
    p.add_argument("--max-steps", type=int, default=None, help="stop after N optimizer steps")
    p.add_argument("--cache-dir", default=None, help="preprocessing cache (default DATA/"
                   ".crog_cache)")
    p.add_argument("--export", default=None, help="copy best.pt here at the end (e.g. "
                   "models/crog_cpu_default.pt)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    overrides = {}
    if args.lr is not None:
        overrides["lr"] = args.lr
    if args.backbone_lr_mult is not None:
        overrides["backbone_lr_mult"] = args.backbone_lr_mult
    if args.milestones is not None:
        overrides["milestones"] = tuple(args.milestones)
    if args.random_init:
        overrides["use_pretrained_clip"] = False
    if args.no_decoder:
        overrides["use_decoder"] = False
    if args.no_grasp:
        overrides["use_grasp"] = False
    if args.per_image is not None:
        overrides["per_image"] = args.per_image
    if args.aux_weight is not None:
        overrides["aux_weight"] = args.aux_weight
    if args.no_category_prior:
        overrides["category_prior"] = False
    overrides.update(parse_setting(item) for item in args.set)
    cfg = get_preset(args.preset, **overrides)
    epochs = args.epochs if args.epochs is not None else cfg.epochs
    batch = args.batch_size if args.batch_size is not None else cfg.batch_size
    warm = args.warmup_steps
    if warm is None:
        warm = 0 if cfg.use_pretrained_clip else 200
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
            if args.val_samples:
                val_ds = open_split(args.data, "val", args.version, cfg, keep_eval=True,
                                    max_samples=args.val_samples, cache_dir=args.cache_dir,
                                    progress=rank == 0 and not args.no_progress)
        if world > 1:
            dist.barrier()
    cfg = fit_aux_classes(cfg, args.data, train_ds)
    train(cfg, train_ds, val_ds, Path(args.out), epochs=epochs, batch_size=batch,
          seed=args.seed, resume=args.resume, time_budget_min=args.time_budget_min,
          workers=args.workers, device=args.device, clip_weights=args.clip_weights,
          warmup_steps=warm, augment=not args.no_augment, data_info=data_recipe(args.data),
          max_steps=args.max_steps, progress=not args.no_progress, export=args.export,
          threads=args.threads, init=args.init)
    return 0
