"""Copy the project's own trained reward and policies from ``outputs/`` into ``models/`` (shipped with the
repository, :mod:`idc.shipped`) and write ``models/MANIFEST.json``: for every file its sha256, size, the run's
``metrics.json`` headline, the git commit and profile it was trained at, and the command that retrains it.

Run from the repository root after the paper-profile pipeline:
    .venv/bin/python tools/ship_models.py [--outputs outputs] [--models models] [--only irl/eth ...]

``--only`` ships just the named folders and keeps the other entries of the existing manifest as they are
(e.g. a retrained reward beside policies trained earlier).

``--reexport`` retrains nothing and copies nothing: it rewrites every checkpoint the manifest lists in the
current :mod:`idc.checkpoint` version (read with ``weights_only=True``, an older version converted; weights,
metadata and config unchanged) and updates only those entries' ``sha256`` and ``bytes``:
    .venv/bin/python tools/ship_models.py --reexport [--models models]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from idc.shipped import sha256

# (relative folder, command that produced it, files to ship)
ITEMS = [
    ("irl/eth", "idc irl train scene=eth profile=paper", ["reward.pt", "metrics.json", "config.yaml", "curves.csv",
                                                          "fig_reward_loss.png"]),
    ("rl/idc_sran-eth-social_force-ppo-fast", "idc rl train algo=ppo_fast profile=paper algo.max_iterations=80",
     ["policy.pt", "metrics.json", "config.yaml", "curves.csv", "fig_losses.png", "fig_tar.png"]),
    ("rl/idc-eth-social_force-ppo-fast", "idc rl train algo=ppo_fast reward.force=false profile=paper algo.max_iterations=80",
     ["policy.pt", "metrics.json", "config.yaml", "curves.csv", "fig_losses.png", "fig_tar.png"]),
    ("rl/adm_rl-eth-social_force-ppo-fast", "idc rl train algo=adm_fast profile=paper algo.max_iterations=80",
     ["policy.pt", "metrics.json", "config.yaml", "curves.csv", "fig_losses.png", "fig_tar.png"]),
]
HEADLINE = ("heldout_auc", "val_zara01_reward_auc", "val_zara02_reward_auc", "val_zara01_margin_auc",
            "val_zara02_margin_auc", "loss_goed", "loss_te", "rounds", "wall_seconds", "iterations", "frames",
            "wall_time_s", "fps_mean", "selected_iteration", "selected_eval_completion", "warm_eval_completion",
            "final_completion", "stop_reason", "git_commit")


def reexport(models: Path) -> int:
    """Rewrite each ``.pt`` of ``models/MANIFEST.json`` in the current checkpoint version; update its sha256
    and bytes (every other field of the manifest is kept as it is). A file already in the current version
    is rewritten too (same content: the bytes do not change)."""
    from idc import checkpoint
    from idc.errors import IdcError

    path = models / "MANIFEST.json"
    if not path.is_file():
        print(f"error: {path}: no manifest to re-export", file=sys.stderr)
        return 1
    manifest = json.loads(path.read_text())
    for entry in manifest.get("entries", []):
        f = models / entry["path"]
        if f.suffix != ".pt":
            continue
        kind = "reward" if f.name == "reward.pt" else "policy"
        try:
            c = checkpoint.load(f, kind)
        except IdcError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        checkpoint.save(f, kind, meta=c.meta, tensors=c.tensors, state=c.state, config=c.config)
        entry["sha256"], entry["bytes"] = sha256(f), f.stat().st_size
        print(f"re-exported {f} (version {c.version} -> {checkpoint.VERSION}, {entry['bytes'] / 1e3:.0f} kB)")
    path.write_text(json.dumps(manifest, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--outputs", default=str(ROOT / "outputs"))
    ap.add_argument("--models", default=str(ROOT / "models"))
    ap.add_argument("--code", default=None, help="a note on the code the models were trained with (commit)")
    ap.add_argument("--only", nargs="+", default=None, metavar="FOLDER",
                    help=f"ship only these folders, keep the manifest's other entries ({', '.join(i[0] for i in ITEMS)})")
    ap.add_argument("--reexport", action="store_true",
                    help="rewrite the manifest's checkpoints in the current checkpoint version (nothing else)")
    args = ap.parse_args(argv)
    out, models = Path(args.outputs), Path(args.models)
    if args.reexport:
        return reexport(models)
    manifest = {"note": "Trained by idc's own pipeline; `idc eval` uses these when outputs/ lacks them "
                        "(idc/shipped.py). Retrain with the command of each entry.", "entries": []}
    items = ITEMS
    if args.only:
        unknown = sorted(set(args.only) - {i[0] for i in ITEMS})
        if unknown:
            print(f"error: --only {unknown}: not shipped folders ({', '.join(i[0] for i in ITEMS)})", file=sys.stderr)
            return 2
        items = [i for i in ITEMS if i[0] in args.only]
        old = models / "MANIFEST.json"
        if old.is_file():
            kept = json.loads(old.read_text())
            manifest = {**kept, "entries": [e for e in kept.get("entries", [])
                                            if e["path"].rsplit("/", 1)[0] not in args.only]}
    entries = {}
    for rel, cmd, files in items:
        src = out / rel
        missing = [f for f in files if not (src / f).is_file()]
        if missing:
            print(f"error: {src}: missing {missing}", file=sys.stderr)
            return 1
        dst = models / rel
        dst.mkdir(parents=True, exist_ok=True)
        for f in files:
            shutil.copy2(src / f, dst / f)
        metrics = json.loads((src / "metrics.json").read_text())
        # the timings and the git commit are in the run record beside the model, not in metrics.json
        record = json.loads((src / "run.json").read_text()) if (src / "run.json").is_file() else {}
        metrics.update(record.get("timings", {}))
        if record.get("git_commit"):
            metrics["git_commit"] = record["git_commit"]
        cfg = yaml.safe_load((src / "config.yaml").read_text())
        main_file = files[0]
        entries[rel] = ({
            "path": f"{rel}/{main_file}", "sha256": sha256(dst / main_file), "bytes": (dst / main_file).stat().st_size,
            "command": cmd, "profile": cfg.get("profile_name"), "seed": cfg.get("seed"),
            "metrics": {k: metrics[k] for k in HEADLINE if k in metrics},
        })
        print(f"shipped {dst / main_file} ({(dst / main_file).stat().st_size / 1e3:.0f} kB)")
    order = {rel: j for j, (rel, _, _) in enumerate(ITEMS)}  # the manifest lists ITEMS in their order
    manifest["entries"] = sorted([*manifest["entries"], *entries.values()],
                                 key=lambda e: order.get(e["path"].rsplit("/", 1)[0], len(order)))
    if args.code:
        manifest["code"] = args.code
    (models / "MANIFEST.json").write_text(json.dumps(manifest, indent=2) + "\n")
    print(f"wrote {models / 'MANIFEST.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
