"""How far round the training pairs go, level by level, against the six test worlds: the
ratio of the free-path distance (envs/path_field.py) to the straight line from start to goal,
and the path length (issue 24, docs/LEVEL3.md section 17).

    python scripts/detour_ratio.py [--config cpu] [section.field=value ...]

The training bank is the one `python -m ctsac_jax.train` with the same config and overrides
builds (loaded from the bank store when it is there); the config needs env.progress_path."""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ctsac_jax import config as C  # noqa: E402


def ratios(bank, fields, env_cfg):
    """Per world, an (n_pairs, 3) array: path / straight, straight (m), path (m)."""
    import jax

    from envs import path_field

    out = []
    for w in range(bank.n_worlds):
        n = int(bank.n_pairs[w])
        s, g = np.asarray(bank.pairs[w, :n, :2]), np.asarray(bank.pairs[w, :n, 2:])
        d = np.asarray(jax.vmap(lambda f, p: path_field.lookup(f, p, env_cfg))(
            fields[w, :n], s))
        e = np.linalg.norm(s - g, axis=1)
        out.append(np.stack([d / np.maximum(e, 1e-6), e, d], 1))
    return out


def training_bank(prog: str, doc: str, argv=None):
    """(config, bank) from `[--config CFG] [section.field=value ...]`: the bank `python -m
    ctsac_jax.train` builds with them (from the bank store when it is there), for the scripts
    that read its pairs' path fields (this one, goal_excess.py); "training bank (...)" printed."""
    ap = argparse.ArgumentParser(prog=prog, description=doc.split("\n\n")[0])
    ap.add_argument("--config", default="cpu")
    ap.add_argument("overrides", nargs="*")
    a = ap.parse_args(argv)
    try:
        cfg = C.validate(C.apply_overrides(C.load(a.config), a.overrides))
    except C.ConfigError as e:
        sys.exit(f"{prog}: {e}")
    if not cfg.env.progress_path:
        sys.exit(f"{prog}: the config has no path fields (env.progress_path=false)")
    from ctsac_jax.bank_store import load_or_build
    from ctsac_jax.trainer import bank_key

    bank, how = load_or_build(bank_key(cfg), cfg.env)
    print(f"training bank ({how})")
    return cfg, bank


def by_level(bank, per_world):
    """(level 1-6, the rows of per_world[w] of the level's worlds stacked) for each level."""
    ls, lc = np.asarray(bank.level_start), np.asarray(bank.level_count)
    for L in range(len(ls)):
        yield L + 1, np.concatenate([per_world[w] for w in range(ls[L], ls[L] + lc[L])])


def main(argv=None):
    cfg, bank = training_bank("detour_ratio", __doc__, argv)
    from envs import path_field
    from envs.test_worlds import TEST_WORLD_NAMES, build_test_bank

    print("| level | pairs | ratio median | p90 | max | ratio > 1.5 | ratio > 2 | path > 30 m "
          "| straight median (m) |\n|---|---|---|---|---|---|---|---|---|")
    for L, r in by_level(bank, ratios(bank, np.asarray(bank.goal_path), cfg.env)):
        q = np.quantile(r[:, 0], [0.5, 0.9])
        print(f"| {L} | {len(r)} | {q[0]:.2f} | {q[1]:.2f} | {r[:, 0].max():.2f} | "
              f"{np.mean(r[:, 0] > 1.5):.3f} | {np.mean(r[:, 0] > 2):.3f} | "
              f"{int(np.sum(r[:, 2] > 30))} | {np.median(r[:, 1]):.1f} |")
    tb = build_test_bank(cfg.env)
    print("\n| test world | ratio | straight (m) | path (m) |\n|---|---|---|---|")
    for i, r in enumerate(ratios(tb, np.asarray(path_field.bank_fields(tb, cfg.env)), cfg.env)):
        print(f"| {TEST_WORLD_NAMES[i]} | {r[0, 0]:.2f} | {r[0, 1]:.1f} | {r[0, 2]:.1f} |")


if __name__ == "__main__":
    main()
