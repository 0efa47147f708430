"""Pictures of worlds: occupancy, robot, goal, LiDAR rays, clustered segments, a trajectory.

    python -m envs.render --level 4 --out level4.png
    python -m envs.render --test 3 --out test3.png
    python -m envs.render --all docs/worlds        # the 12 pictures of docs/
    python -m envs.render --pair-distances docs/worlds/pair_distances.png

The trajectory comes from a greedy goal-seeking controller with a reactive swerve: it shows
what the world does to a policy that ignores history (it walks into dead ends).
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np


def greedy_action(obs, cfg):
    """Heads for the goal, turns away when the front segments are close (a myopic baseline)."""
    d = cfg.n_segments
    segs = obs[:d] * cfg.max_range
    angle = obs[d + 3] * np.pi
    front = segs[3 * d // 8: 3 * d // 8 + 2 * (3 * d // 4) // 8 + 1].min()
    w = np.clip(2.0 * angle, -1, 1)
    left = segs[3 * d // 8: 3 * d // 4].mean()
    right = segs[: 3 * d // 8].mean()
    if front < 0.8:
        w = 1.0 if left > right else -1.0
    v = 0.1 if front < 0.8 else min(1.0, 0.3 + 0.7 * (1 - abs(angle) / np.pi))
    return np.array([2 * v - 1, w], np.float32)


def rollout(env, bank, world, key, steps=400, policy=None):
    """Trajectory (T, 2) of one episode in `world` (no auto-reset), and its last state."""
    import jax

    policy = policy or (lambda o: greedy_action(o, env.cfg))
    st = jax.jit(lambda k: env.reset_with(bank, k, world=world))(key)
    step = jax.jit(lambda s, a: env.step_with(bank, s, a, auto_reset=False))
    traj = [np.asarray(st.pipeline_state.robot.pos)]
    for _ in range(steps):
        st = step(st, policy(np.asarray(st.obs)))
        traj.append(np.asarray(st.pipeline_state.robot.pos))
        if float(st.done):
            break
    return np.array(traj), st


def draw(ax, env, bank, world, key, title="", traj=True):
    import jax
    import jax.numpy as jnp
    from matplotlib.patches import Circle

    from envs import lidar

    cfg = env.cfg
    occ = np.asarray(bank.occ[world])
    S = cfg.arena_size
    ax.imshow(occ, origin="lower", extent=[0, S, 0, S], cmap="Greys", vmin=0, vmax=1.3)
    st = env.reset_with(bank, key, world=world)
    s = st.pipeline_state
    p, th = np.asarray(s.robot.pos), float(s.robot.theta)
    clean, _ = env._scan(bank, s, key)
    ranges = np.asarray(clean)
    ang = th + lidar.beam_angles(cfg.n_beams)
    for a, r in zip(ang[::4], ranges[::4]):
        ax.plot([p[0], p[0] + r * np.cos(a)], [p[1], p[1] + r * np.sin(a)], color="tab:orange",
                lw=0.3, alpha=0.6)
    # Clustered segments: each segment's minimum drawn as an arc at that range.
    edges = lidar.segment_edges(cfg.n_segments, cfg.segmentation) + th
    segs = np.asarray(lidar.cluster(jnp.asarray(ranges), env._table))
    for m, r in enumerate(segs):
        arc = np.linspace(edges[m], edges[m + 1], 8)
        ax.plot(p[0] + r * np.cos(arc), p[1] + r * np.sin(arc), color="tab:red", lw=0.8)
    on = np.asarray(s.dyn_on)
    for c, r in zip(np.asarray(s.dyn_pos)[on], np.asarray(s.dyn_rad)[on]):
        ax.add_patch(Circle(c, r, color="tab:purple", alpha=0.6))
    if traj:
        path, _ = rollout(env, bank, world, key)
        ax.plot(path[:, 0], path[:, 1], color="tab:blue", lw=1.2, label="greedy rollout")
    g = np.asarray(s.goal)
    ax.add_patch(Circle(p, cfg.robot_radius, color="tab:green"))
    ax.plot([p[0], p[0] + 0.6 * np.cos(th)], [p[1], p[1] + 0.6 * np.sin(th)], color="k", lw=1.5)
    ax.plot(*g, marker="*", color="gold", markersize=14, markeredgecolor="k")
    ax.set_xlim(0, S), ax.set_ylim(0, S), ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.set_xticks([]), ax.set_yticks([])


def render(which: str, index: int, out: str, seed: int = 0, cfg=None):
    import jax
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from envs.config import EnvConfig
    from envs.nav_env import NavEnv

    cfg = cfg or EnvConfig()
    key = jax.random.PRNGKey(seed)
    if which == "test":
        from envs.test_worlds import TEST_WORLD_NAMES, build_test_bank

        bank, world, title = build_test_bank(cfg), index - 1, TEST_WORLD_NAMES[index - 1]
    else:
        from envs.worlds import LEVELS, generate_level, stack_bank

        bank = stack_bank([generate_level(key, index - 1, cfg, 1)])
        world, title = 0, f"Level {index}: {LEVELS[index - 1].name}"
    env = NavEnv(cfg, bank)
    fig, ax = plt.subplots(figsize=(5, 5))
    draw(ax, env, bank, world, jax.random.fold_in(key, 2), title)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def overview(paths, out: str, cols: int = 6):
    """One picture of many: the rendered PNGs in a grid (training levels above, tests below)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = -(-len(paths) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3 * cols, 3 * rows))
    for ax in np.ravel(axes):
        ax.axis("off")
    for ax, p in zip(np.ravel(axes), paths):
        ax.imshow(plt.imread(p))
    fig.tight_layout(pad=0.2)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def level_pair_distances(bank):
    """[per level: the distances (m) of every stored start-goal pair of a training bank]."""
    pairs, n = np.asarray(bank.pairs), np.asarray(bank.n_pairs)
    d = np.hypot(pairs[..., 2] - pairs[..., 0], pairs[..., 3] - pairs[..., 1])
    return [np.concatenate([d[w, :n[w]] for w in range(s0, s0 + k)])
            for s0, k in zip(np.asarray(bank.level_start), np.asarray(bank.level_count))]


def test_pair_distances(cfg):
    """{name: start-goal distance (m)} of the six test worlds."""
    from envs.test_worlds import TEST_WORLD_NAMES, build_test_bank

    p = np.asarray(build_test_bank(cfg).pairs[:, 0])
    return dict(zip(TEST_WORLD_NAMES, np.hypot(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1]).tolist()))


def pair_distances(out: str, worlds: int = 64, seed: int = 0, cfg=None, bank=None):
    """Per training level, the histogram of a training bank's start-goal distances (`worlds`
    worlds a level from `seed`, or `bank`) beside the six test worlds' distances; writes OUT
    (PNG) and OUT with .json (the figures behind it)."""
    import json

    import jax
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from envs.config import EnvConfig
    from envs.worlds import LEVELS, build_bank

    cfg = cfg or EnvConfig()
    if bank is None:
        bank = build_bank(jax.random.PRNGKey(seed), cfg, worlds_per_level=worlds)
    worlds = int(np.asarray(bank.level_count).max())
    per_level = level_pair_distances(bank)
    tests = test_pair_distances(cfg)
    top = max(float(np.hypot(cfg.arena_size, cfg.arena_size)), max(map(np.max, per_level)))
    bins = np.arange(0.0, top + 1.0, 1.0)
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
    stats = []
    for lv, (ax, d) in enumerate(zip(np.ravel(axes), per_level)):
        lo, hi = LEVELS[lv].pair_dist
        ax.hist(d, bins=bins, color="tab:blue", alpha=0.8, label="training pairs")
        for i, (name, t) in enumerate(tests.items()):
            ax.axvline(t, color="tab:red", lw=1.2, ls="--", label="test worlds" if i == 0 else None)
            ax.text(t, 1.0, name.split()[0], color="tab:red", fontsize=7, rotation=90,
                    ha="right", va="top", transform=ax.get_xaxis_transform())
        ax.axvline(cfg.goal_dist_clip, color="k", lw=1, ls=":",
                   label=f"observation clip ({cfg.goal_dist_clip:g} m)")
        rng = (f"{lo:g}-{hi:g} m" if np.isfinite(hi)
               else f"from {lo:g} m, as far as the world allows")
        ax.set_title(f"Level {lv + 1}: {LEVELS[lv].name}\n{rng}", fontsize=8)
        ax.set_xlim(0, top)
        stats.append(dict(level=lv + 1, range_m=[lo, hi if np.isfinite(hi) else None],
                          pairs=int(len(d)), min=float(d.min()), median=float(np.median(d)),
                          p90=float(np.percentile(d, 90)), max=float(d.max()),
                          at_least_14m=float((d >= 14.0).mean()),
                          at_least_clip=float((d >= cfg.goal_dist_clip).mean())))
    for ax in axes[-1]:
        ax.set_xlabel("start-goal distance (m)")
    for ax in axes[:, 0]:
        ax.set_ylabel("pairs")
    axes[0, 0].legend(fontsize=7, loc="upper right")
    fig.suptitle(f"Training start-goal distances ({worlds} worlds x up to {cfg.pairs_per_world} "
                 f"pairs a level, seed {seed}) and the six test worlds' (dashed)", fontsize=10)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    with open(os.path.splitext(out)[0] + ".json", "w") as f:
        json.dump(dict(worlds_per_level=worlds, seed=seed, levels=stats, test_worlds=tests,
                       goal_dist_clip=cfg.goal_dist_clip, goal_dist_scale=cfg.goal_dist_scale),
                  f, indent=1)
    return out, stats, tests


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--level", type=int, choices=range(1, 7), help="training level 1-6")
    g.add_argument("--test", type=int, choices=range(1, 7), help="test world 1-6")
    g.add_argument("--all", metavar="DIR", help="write level1-6.png, test1-6.png and overview.png into DIR")
    g.add_argument("--pair-distances", metavar="PNG",
                   help="histogram of each level's start-goal distances beside the test worlds' "
                        "(and PNG's .json)")
    ap.add_argument("--worlds", type=int, default=64, help="with --pair-distances: worlds a level")
    ap.add_argument("--out", default=None, help="PNG path (default: level<N>.png / test<N>.png)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--serpentine", action="store_true",
                    help="with --level: a serpentine world of that level (env.serpentine_share=1)")
    ap.add_argument("--deadend", action="store_true",
                    help="with --level: a dead-end world of that level (env.deadend_share=1)")
    a = ap.parse_args(argv)
    for flag in ("serpentine", "deadend"):
        if getattr(a, flag) and not a.level:
            ap.error(f"--{flag} draws a training level's world: give --level N")
    if a.pair_distances:
        out, stats, tests = pair_distances(a.pair_distances, a.worlds, a.seed)
        for r in stats:
            print(f"level {r['level']}: {r['pairs']} pairs, {r['min']:.1f}-{r['max']:.1f} m, "
                  f"median {r['median']:.1f}, >= 14 m {r['at_least_14m']:.2f}", flush=True)
        print("test worlds: " + ", ".join(f"{n.split()[0]} {d:.1f}" for n, d in tests.items()))
        print(out)
        return 0
    if a.all:
        paths = []
        for kind in ("level", "test"):
            for i in range(1, 7):
                paths.append(render(kind, i, os.path.join(a.all, f"{kind}{i}.png"), a.seed))
                print(paths[-1], flush=True)
        print(overview(paths, os.path.join(a.all, "overview.png")))
        return 0
    kind, i = ("level", a.level) if a.level else ("test", a.test)
    cfg = None
    if a.serpentine:
        from envs.config import EnvConfig

        cfg = EnvConfig(serpentine_share=1.0, serpentine_levels=(a.level,))
    if a.deadend:
        from envs.config import EnvConfig

        cfg = (cfg or EnvConfig()).replace(deadend_share=1.0, deadend_levels=(a.level,))
    print(render(kind, i, a.out or f"{kind}{i}.png", a.seed, cfg))
    return 0


if __name__ == "__main__":
    sys.exit(main())
