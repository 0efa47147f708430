"""A trained policy's mean actions on its level's training worlds beside the privileged
demonstrator's label (envs/expert.py) at every state the policy reaches: what the demonstrator
would have done in the steps before each collision.

    python scripts/crash_labels.py RUN_DIR [--level 6] [--runs 8] [--no-dynamic] [--out F.json]

(scripts/level_success.py gives the outcomes of the same episodes, with the same keys.)

Why (docs/LEVEL3.md section 29): level 6's failures are collisions with the static world, and
the actor's regression error to the demonstrator stays high (0.4-0.6) at every weight tried.
Whether the policy crashes where the demonstrator turns the other way (a choice of side the
observation cannot show, which a squared error averages towards straight ahead), or where it
would stop and turn the same way, calls for different fixes.

Actions are the policy's outputs in [-1, 1]^2: v = (a_v + 1) / 2 x v_max (-1 stands still),
w = a_w x w_max. Printed per outcome and window of steps before the episode's end: the mean
squared gap (summed over v and w), the mean v and |w| of both, the share of steps where the
two turn opposite ways; then the same for steps near a wall (least range < --near m), the
|w| histograms, and every collision's last eight steps."""

from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

WINDOWS = ((0, 5), (6, 20))  # steps before the end, inclusive


def episode_ends(new: np.ndarray):
    """(steps, R) bool, True at the step an episode ended: (end step per run, ended)."""
    return np.argmax(new, 0), new.any(0)


def window_rows(act, lab, end, runs, k0: int, k1: int):
    """The (policy, label) actions of the steps k0..k1 before each listed run's end."""
    cut = [(slice(max(end[i] - k1, 0), max(end[i] - k0, -1) + 1), i) for i in runs]
    if not cut:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.concatenate([act[c] for c in cut]), np.concatenate([lab[c] for c in cut])


def compare(a: np.ndarray, b: np.ndarray) -> dict:
    """Policy actions a against labels b, (N, 2) each."""
    if not len(a):
        return dict(steps=0)
    return dict(steps=int(len(a)), gap=float(((a - b) ** 2).sum(-1).mean()),
                v_policy=float(a[:, 0].mean()), v_label=float(b[:, 0].mean()),
                abs_w_policy=float(np.abs(a[:, 1]).mean()),
                abs_w_label=float(np.abs(b[:, 1]).mean()),
                w_opposite=float(np.mean(np.sign(a[:, 1]) * np.sign(b[:, 1]) < 0)),
                w_opposite_label_turning=float(np.mean(
                    (np.abs(b[:, 1]) > 0.5) & (np.sign(a[:, 1]) * np.sign(b[:, 1]) < 0))))


def summarize(act, lab, alive, new, collision, success, min_range, near: float = 0.45) -> dict:
    """act, lab: (steps, R, 2); alive, new: (steps, R) bool (live before the step, ended at
    it); collision, success: (R,) bool; min_range: (steps, R) least LiDAR range (m)."""
    end, _ = episode_ends(new)
    res = dict(episodes=int(act.shape[1]), success=float(success.mean()),
               collision=float(collision.mean()),
               all_steps=compare(act[alive], lab[alive]))
    for name, sel in (("collision", collision), ("success", success)):
        runs = np.where(sel)[0]
        for k0, k1 in WINDOWS:
            res[f"{name}_{k0}_{k1}"] = compare(*window_rows(act, lab, end, runs, k0, k1))
    close = alive & (min_range < near)
    res["near_wall"] = dict(share_of_steps=float(close.sum() / max(alive.sum(), 1)),
                            **compare(act[close], lab[close]))
    bins = np.linspace(0, 1, 11)
    hist = lambda x: (np.histogram(x, bins)[0] / max(len(x), 1)).round(3).tolist()  # noqa: E731
    res["abs_w_hist"] = dict(bins=bins.round(1).tolist(), policy=hist(np.abs(act[alive][:, 1])),
                             label=hist(np.abs(lab[alive][:, 1])),
                             policy_near_wall=hist(np.abs(act[close][:, 1])))
    return res


def rollout_with_labels(run: str, level: int, runs: int, no_dynamic: bool):
    import jax
    import jax.numpy as jnp

    from ctsac_jax import policy_io
    from ctsac_jax.trainer import bank_key
    from envs import expert
    from envs.nav_env import NavEnv
    from envs.worlds import build_bank

    cfg, agent, params, step = policy_io.load(run)
    if not cfg.env.progress_path:
        sys.exit("error: the demonstrator needs the run's path fields (env.progress_path=true)")
    if not 1 <= level <= cfg.env.n_levels:
        sys.exit(f"error: --level takes 1-{cfg.env.n_levels}, got {level}")
    bank = build_bank(bank_key(cfg), cfg.env)
    if no_dynamic:
        bank = bank.replace(n_dynamic=jnp.zeros_like(bank.n_dynamic))
    first, n = int(bank.level_start[level - 1]), int(bank.level_count[level - 1])
    world = jnp.asarray(np.repeat(np.arange(first, first + n), runs))
    steps, T = int(cfg.env.max_steps[level - 1]), cfg.agent.history
    env = NavEnv(cfg.env, bank, episode_steps=steps)
    keys = jax.random.split(jax.random.PRNGKey(level), len(world))  # level_success's keys

    @jax.jit
    def roll(params):
        R = keys.shape[0]
        st = jax.vmap(lambda k, w: env.reset_with(bank, k, world=w))(keys, world)
        last = jnp.arange(T) == T - 1
        hist = (jnp.zeros((R, T, env.observation_size)).at[:, -1].set(st.obs),
                jnp.broadcast_to(last, (R, T)), jnp.broadcast_to(last, (R, T)))

        def body(carry, k):
            st, (ho, hf, hv), done = carry
            act = agent.act(params, ho, hf, hv, k, deterministic=True)
            lab = jax.vmap(lambda s: expert.action(cfg.env, bank, s))(st.pipeline_state)
            nxt = jax.vmap(lambda s, a: env.step_with(bank, s, a, auto_reset=False))(st, act)
            new = (nxt.done > 0) & ~done
            rec = dict(act=act, lab=lab, alive=~done, new=new,
                       collision=nxt.metrics["collision"], success=nxt.metrics["success"],
                       min_range=st.pipeline_state.min_range)
            st = jax.tree.map(lambda a, b: jnp.where(
                done.reshape((-1,) + (1,) * (a.ndim - 1)), a, b), st, nxt)
            roll_ = lambda h, x: jnp.concatenate([h[:, 1:], x[:, None]], 1)  # noqa: E731
            hist = (roll_(ho, st.obs), roll_(hf, jnp.zeros((R,), bool)),
                    roll_(hv, jnp.ones((R,), bool)))
            return (st, hist, done | new), rec

        _, rec = jax.lax.scan(body, (st, hist, jnp.zeros((R,), bool)),
                              jax.random.split(keys[0], steps))
        return rec

    rec = jax.tree.map(np.asarray, roll(params))
    end, ended = episode_ends(rec["new"])
    at_end = lambda x: np.where(ended, x[end, np.arange(x.shape[1])] > 0, False)  # noqa: E731
    return rec, at_end(rec["collision"]), at_end(rec["success"]), np.asarray(world), step


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run")
    ap.add_argument("--level", type=int, default=6)
    ap.add_argument("--runs", type=int, default=8, help="runs per world")
    ap.add_argument("--no-dynamic", action="store_true", help="no moving discs in any world")
    ap.add_argument("--near", type=float, default=0.45, help="m of least range called near")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    rec, coll, succ, world, step = rollout_with_labels(a.run, a.level, a.runs, a.no_dynamic)
    res = summarize(rec["act"], rec["lab"], rec["alive"], rec["new"], coll, succ,
                    rec["min_range"], a.near)
    print(f"{a.run}: checkpoint {step}, level {a.level}, {res['episodes']} episodes, success "
          f"{res['success']:.2f}, collision {res['collision']:.2f}")
    for key, r in res.items():
        if isinstance(r, dict) and "gap" in r:
            print(f"  {key:18s} {r['steps']:6d} steps  gap {r['gap']:.3f}  v policy "
                  f"{r['v_policy']:+.2f} label {r['v_label']:+.2f}  |w| policy "
                  f"{r['abs_w_policy']:.2f} label {r['abs_w_label']:.2f}  turning opposite "
                  f"{r['w_opposite']:.2f} (label |w| > 0.5: {r['w_opposite_label_turning']:.2f})")
    h = res["abs_w_hist"]
    for k in ("policy", "label", "policy_near_wall"):
        print(f"  |w| by 0.1, {k:16s} {h[k]}")
    end, _ = episode_ends(rec["new"])
    for i in np.where(coll)[0]:
        e = int(end[i])
        print(f"collision: run {i}, world {int(world[i])}, step {e}; (v, w) policy | label, "
              f"least range")
        for t in range(max(e - 7, 0), e + 1):
            p, q = rec["act"][t, i], rec["lab"][t, i]
            print(f"  {t - e:+d}  {p[0]:+.2f} {p[1]:+.2f} | {q[0]:+.2f} {q[1]:+.2f}  "
                  f"{rec['min_range'][t, i]:.2f} m")
    if a.out:
        with open(a.out, "w") as f:
            json.dump(dict(run=a.run, checkpoint=step, level=a.level, **res), f, indent=1)


if __name__ == "__main__":
    main()
