"""Where a policy loses time on the six test worlds (issue 24, docs/LEVEL3.md section 19): per
world, from its runs' trajectories (the end-of-run evaluation's keys and rollout), the mean
speed, the share of steps below 0.2 m/s, the time it takes to get 3 m from the start, and the
mean speed by room (distance from the body to the nearest wall, the bank's clearance field).

    python scripts/speed_profile.py POLICY_DIR [--runs 20] [--json F] [--demonstrator]

--demonstrator drives the runs with the privileged demonstrator (envs/expert.py) under the
policy's environment config instead of the policy, for the same figures."""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

ROOM_BINS = (0.0, 0.3, 0.6, 1.0, 2.0, np.inf)  # m of room beyond the body
SLOW = 0.2  # m/s
LEAVE = 3.0  # m from the start


def demonstrator_runs(cfg, bank, env, world, keys, max_steps):
    """Trajectories (list of (steps + 1, 2)) and success flags of the demonstrator's runs."""
    import jax
    import jax.numpy as jnp

    from envs import expert

    @jax.jit
    def roll(keys):
        st = jax.vmap(lambda k: env.reset_with(bank, k, world=world))(keys)

        def body(c, _):
            st, ended, ok = c
            a = jax.vmap(lambda s: expert.action(cfg, bank, s))(st.pipeline_state)
            nx = jax.vmap(lambda s, a: env.step_with(bank, s, a, auto_reset=False))(st, a)
            new = (nx.done > 0) & ~ended
            ok = ok | (new & (nx.metrics["success"] > 0))
            keep = lambda a, b: jnp.where(  # noqa: E731
                ended.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)
            st = jax.tree.map(keep, st, nx)
            r = st.pipeline_state.robot
            return (st, ended | new, ok), (jnp.stack([r.x, r.y], -1), ended)

        n = keys.shape[0]
        r0 = st.pipeline_state.robot  # Robot.pos stacks x and y first: (2, n) when batched
        start = jnp.stack([r0.x, r0.y], -1)
        (_, _, ok), (pos, ended) = jax.lax.scan(
            body, (st, jnp.zeros(n, bool), jnp.zeros(n, bool)), None, length=max_steps)
        return start, pos, ended, ok

    start, pos, ended, ok = (np.asarray(x) for x in roll(keys))
    trajs = []
    for i in range(len(start)):
        steps = int(np.argmax(ended[:, i])) if ended[:, i].any() else max_steps
        trajs.append(np.concatenate([start[i][None], pos[:steps, i]], 0))
    return trajs, ok.astype(float)


def profile(trajs, field_w, cfg):
    import jax.numpy as jnp

    from envs import raycast

    speed, room, leave = [], [], []
    for t in trajs:
        speed.append(np.linalg.norm(np.diff(t, axis=0), axis=1) / cfg.dt)
        ij = np.clip((t[1:] / cfg.cell_size).astype(int), 0, cfg.grid_size - 1)
        room.append(np.asarray(raycast.clearance(jnp.asarray(field_w[ij[:, 1], ij[:, 0]]),
                                                 cfg.cell_size)) - cfg.robot_radius)
        far = np.nonzero(np.linalg.norm(t - t[0], axis=1) > LEAVE)[0]
        leave.append(far[0] * cfg.dt if len(far) else np.nan)
    speed, room = np.concatenate(speed), np.concatenate(room)
    by_room = []
    for a, b in zip(ROOM_BINS, ROOM_BINS[1:]):
        m = (room >= a) & (room < b)
        by_room.append(dict(room_m=[a, None if np.isinf(b) else b], share=float(m.mean()),
                            speed=float(speed[m].mean()) if m.any() else None))
    return dict(mean_speed=float(speed.mean()), slow_share=float((speed < SLOW).mean()),
                leave_s=float(np.nanmean(leave)) if np.isfinite(leave).any() else None,
                by_room=by_room)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("policy_dir")
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--json", default=None)
    ap.add_argument("--demonstrator", action="store_true")
    a = ap.parse_args(argv)
    if a.runs < 1:
        ap.error(f"--runs: must be >= 1, got {a.runs}")

    from ctsac_jax.rollout import PolicyMethod, run_keys
    from envs import path_field
    from envs.nav_env import NavEnv
    from envs.test_worlds import TEST_WORLD_NAMES, build_test_bank

    m = PolicyMethod(a.policy_dir)
    cfg = m.cfg.env
    bank = build_test_bank(cfg)
    if a.demonstrator:
        bank = bank.replace(goal_path=path_field.bank_fields(bank, cfg))
    steps = cfg.eval_max_steps
    env = NavEnv(cfg, bank, episode_steps=steps)
    field = np.asarray(bank.field)
    out = dict(policy=a.policy_dir, driver="demonstrator" if a.demonstrator else m.name,
               runs=a.runs, worlds={})
    for w, name in enumerate(TEST_WORLD_NAMES):
        keys = run_keys(0, bank, w, a.runs)
        if a.demonstrator:
            trajs, ok = demonstrator_runs(cfg, bank, env, w, keys, steps)
        else:
            res, trajs = m.run(env, bank, w, keys, steps)
            ok = np.asarray(res["success"], float)
        r = dict(SR=float(np.mean(ok)), **profile(trajs, field[w], cfg))
        out["worlds"][name] = r
        rooms = " ".join(f"{b['room_m'][0]:g}-{b['room_m'][1] or 'inf'}: "
                         + (f"{b['speed']:.2f} ({b['share']:.2f})" if b["speed"] is not None
                            else "-") for b in r["by_room"])
        print(f"{name[:28]:28s} SR {r['SR']:.2f} speed {r['mean_speed']:.2f} m/s, below "
              f"{SLOW} m/s {r['slow_share']:.2f}, {LEAVE:g} m from the start after "
              f"{r['leave_s']:.1f} s | speed (share of steps) by room, m: {rooms}", flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
