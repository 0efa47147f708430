"""Throughput, latency and sensing figures: `python -m ctsac_jax.bench {env,raycast,train,...}`.

  env      full environment step (dynamics, ray casting, clustering, reward, auto-reset with
           new worlds) under a goal-seeking controller, robot-steps/s at several robot counts,
           device memory per robot; and the ray caster against the JaxNav-style fixed-step peer
           on the same worlds and poses, with both accuracies against exact traversal
  raycast  the ray caster's loop-unroll and iteration variants (for tuning on a new device)
  train    SAC update time (compact and paper sizes), compile time, kernels per update (GPU)
  loop     a config's training iteration: robot-steps/s, and the shares of the updates, the
           environment and acting
  latency  batch-1 decision time of the exported PyTorch policy, preprocessing included
  mjx      robot-steps/s of the MJX physics environment (envs/mjx_env.py) beside the kinematic
           one, on the same test worlds (or --world K), robot count and goal-seeking driver
  tracking how the MJX robot follows the kinematic robot's command profile at each floor
           friction x motor limit (--friction, --motor-limit): speed-up, wheel slip, turn rate
  gaps     how much of a wall's gap (--gap m wide) each LiDAR feature shows: eq. 1's minima at
           32, 64, 96 segments, segment means, both, and the raw beams, by distance to the gap
           over --poses poses (envs/gap_view.py)

Figures are printed as a table and, with --json PATH, written as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np


def _sync(x):
    jax.block_until_ready(x)
    return x


def _time(f, *args, reps=5):
    """Median seconds of f(*args) after one warm-up call (compilation excluded)."""
    _sync(f(*args))
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        _sync(f(*args))
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def _device_name():
    d = jax.devices()[0]
    return f"{jax.default_backend()}:{d.device_kind}"


def _bytes_in_use():
    try:
        s = jax.devices()[0].memory_stats()
        return s.get("bytes_in_use") if s else None
    except Exception:  # CPU backends may not report
        return None


def greedy_policy(obs, cfg):
    """A goal-seeking controller in JAX (the benchmark's 'realistic' driver)."""
    d = cfg.n_segments
    segs = obs[:, :d] * cfg.max_range
    angle = obs[:, d + 3] * jnp.pi
    n_front = 3 * d // 4
    front = segs[:, n_front // 2 - 2: n_front // 2 + 2].min(-1)
    left = segs[:, n_front // 2: n_front].mean(-1)
    right = segs[:, : n_front // 2].mean(-1)
    w = jnp.clip(2.0 * angle, -1, 1)
    blocked = front < 0.8
    w = jnp.where(blocked, jnp.where(left > right, 1.0, -1.0), w)
    v = jnp.where(blocked, 0.1, 0.3 + 0.7 * (1 - jnp.abs(angle) / jnp.pi))
    return jnp.stack([2 * v - 1, w], -1)


def bench_env(sizes, steps=100, worlds_per_level=32, peer=True):
    from envs import lidar, numpy_ref, raycast
    from envs.config import EnvConfig
    from envs.nav_env import NavEnv
    from envs.worlds import build_bank

    cfg = EnvConfig(worlds_per_level=worlds_per_level)
    t = time.perf_counter()
    bank = _sync(build_bank(jax.random.PRNGKey(0), cfg))
    bank_s = time.perf_counter() - t
    bank_bytes = sum(x.nbytes for x in jax.tree.leaves(bank))
    env = NavEnv(cfg, bank)
    rows = []
    for n in sizes:
        base = _bytes_in_use()
        reset = jax.jit(jax.vmap(env.reset_with, in_axes=(None, 0, None)))
        st = _sync(reset(bank, jax.random.split(jax.random.PRNGKey(1), n),
                         env.default_level_probs))
        state_bytes = sum(x.nbytes for x in jax.tree.leaves(st))

        def run(st, bank):
            def body(s, _):
                s = jax.vmap(env.step_with, in_axes=(None, 0, 0))(bank, s, greedy_policy(s.obs, cfg))
                return s, s.done.sum()
            return jax.lax.scan(body, st, None, length=steps)

        f = jax.jit(run)
        t = time.perf_counter()
        c = f.lower(st, bank).compile()
        compile_s = time.perf_counter() - t
        try:
            temp = c.memory_analysis().temp_size_in_bytes
        except Exception:
            temp = None
        sec = _time(lambda: c(st, bank))
        st2, dones = c(st, bank)
        peak = _bytes_in_use()
        rows.append(dict(robots=n, robot_steps_per_s=n * steps / sec,
                         episodes_per_1k_steps=1000 * float(jnp.sum(dones)) / (n * steps),
                         compile_s=compile_s,
                         state_bytes_per_robot=state_bytes / n,
                         temp_bytes_per_robot=None if temp is None else temp / n,
                         bank_bytes_per_robot=bank_bytes / n,
                         device_bytes_per_robot=None if peak is None or base is None
                         else (peak - base + bank_bytes) / n))
        del st, st2
    out = dict(device=_device_name(), bank_worlds=int(bank.n_worlds), bank_build_s=bank_s,
               bank_bytes=bank_bytes, steps_per_call=steps, env=rows)
    if peer:
        out["raycast_vs_peer"] = bench_peer(bank, cfg, sizes)
    return out


def bench_peer(bank, cfg, sizes, accuracy_poses=200):
    """Scans/s of our caster and the fixed-step peer, same worlds and poses, and accuracy."""
    from envs import lidar, numpy_ref, raycast

    G = cfg.grid_size
    ang = jnp.asarray(lidar.beam_angles(cfg.n_beams), jnp.float32)
    rng = np.random.default_rng(0)
    rows = []
    for n in sizes:
        w = rng.integers(bank.n_worlds, size=n)
        q = rng.integers(int(bank.pairs.shape[1]), size=n)
        p = np.asarray(bank.pairs)[w, q, :2] + rng.normal(0, 0.3, (n, 2))
        th = rng.uniform(-np.pi, np.pi, n)
        args = (jnp.asarray(w, jnp.int32), jnp.asarray(p, jnp.float32), jnp.asarray(th, jnp.float32))
        ours = jax.jit(jax.vmap(lambda b, o, t: raycast.cast_grid(
            bank.field.reshape(-1), b * G * G, G, cfg.cell_size, o, t + ang, cfg.max_range,
            cfg.raycast_iters, cfg.unroll)))
        peer = jax.jit(jax.vmap(lambda b, o, t: raycast.cast_fixed_step(
            bank.occ.reshape(-1), b * G * G, G, cfg.cell_size, o, t + ang, cfg.max_range)))
        try:
            t_ours = _time(ours, *args)
            t_peer = _time(peer, *args)
        except Exception as e:  # e.g. out of memory for the peer at the largest size
            rows.append(dict(robots=n, error=str(e).splitlines()[0][:200]))
            continue
        row = dict(robots=n, ours_scans_per_s=n / t_ours, peer_scans_per_s=n / t_peer,
                   speedup=t_peer / t_ours)
        if n == sizes[0]:
            r_o, r_p = np.asarray(ours(*args)), np.asarray(peer(*args))
            e_o, e_p = [], []
            for i in range(min(accuracy_poses, n)):
                a = np.asarray(jnp.asarray(th[i], jnp.float32) + ang, np.float64)
                ref = numpy_ref.raycast_aw(np.asarray(bank.occ[w[i]]), cfg.cell_size,
                                           np.asarray(args[1][i], np.float64), a, cfg.max_range)
                e_o.append(np.abs(r_o[i] - ref))
                e_p.append(np.abs(r_p[i] - ref))
            e_o, e_p = np.concatenate(e_o), np.concatenate(e_p)
            row.update(ours_mean_abs_err_m=float(e_o.mean()), peer_mean_abs_err_m=float(e_p.mean()),
                       ours_within_cell=float((e_o <= cfg.cell_size).mean()),
                       peer_within_cell=float((e_p <= cfg.cell_size).mean()),
                       ours_max_err_m=float(e_o.max()), peer_max_err_m=float(e_p.max()))
        rows.append(row)
    return rows


def bench_raycast(n=16384, unrolls=(1, 4, 8, 32), iters=(32,)):
    from envs import lidar, raycast
    from envs.config import EnvConfig
    from envs.worlds import build_bank

    cfg = EnvConfig(worlds_per_level=32)
    bank = build_bank(jax.random.PRNGKey(0), cfg)
    G = cfg.grid_size
    ang = jnp.asarray(lidar.beam_angles(cfg.n_beams), jnp.float32)
    rng = np.random.default_rng(0)
    w = rng.integers(bank.n_worlds, size=n)
    p = np.asarray(bank.pairs)[w, 0, :2] + rng.normal(0, 0.3, (n, 2))
    args = (jnp.asarray(w, jnp.int32), jnp.asarray(p, jnp.float32),
            jnp.asarray(rng.uniform(-3, 3, n), jnp.float32))
    rows = []
    for it in iters:
        for u in unrolls:
            f = jax.jit(jax.vmap(lambda b, o, t: raycast.cast_grid(
                bank.field.reshape(-1), b * G * G, G, cfg.cell_size, o, t + ang, cfg.max_range,
                it, u)))
            rows.append(dict(robots=n, iters=it, unroll=u, scans_per_s=n / _time(f, *args)))
    return dict(device=_device_name(), raycast=rows)


def bench_train(sizes=(("compact", 128), ("paper", 1024)), batches=(256,), robots=(),
                dtype=None, reps=10, configs=(), overrides=()):
    """Isolated SAC update times. `sizes`: (name, embed) of the paper's architecture;
    `configs`: (config name, [batches]) whose agent section, after `overrides`
    (section.field=value), is timed at each batch. On a GPU each row also counts the kernels
    one update launches and their device-busy time (ctsac_jax.profiling)."""
    from ctsac_jax.profiling import device_kernels
    import dataclasses

    from ctsac_jax import config as config_mod
    from ctsac_jax.config import AgentConfig, Config, TrainConfig, label_dim, validate
    from ctsac_jax.sac import SAC
    from envs.config import EnvConfig

    out = dict(device=_device_name(), updates=[], chunks=[])
    todo = []
    for name, E in sizes:
        for B in batches:
            kw = dict(embed=E, batch_size=B)
            if dtype:
                kw["compute_dtype"] = dtype
            todo.append((name, AgentConfig(**kw), 36))
    for name, bs in configs:
        c0 = validate(config_mod.apply_overrides(config_mod.load(name), list(overrides)))
        for B in bs:
            # the config's own observation size (segment means, memories widen it)
            todo.append((name, dataclasses.replace(c0.agent, batch_size=B, **(
                dict(compute_dtype=dtype) if dtype else {})), c0.env.obs_size))
    for name, a, D in todo:
        E, B = a.embed, a.batch_size
        sac = SAC(a, D)
        st = sac.init(jax.random.PRNGKey(0))
        T = sac.window()  # transitions per window: history + n_step - 1
        rng = np.random.default_rng(0)
        batch = dict(obs=jnp.asarray(rng.uniform(0, 1, (B, T + 1, D)), jnp.float32),
                     first=jnp.asarray(rng.uniform(size=(B, T + 1)) < 0.05),
                     action=jnp.asarray(rng.uniform(-1, 1, (B, T, 2)), jnp.float32),
                     reward=jnp.asarray(rng.normal(size=(B, T)), jnp.float32),
                     term=jnp.zeros((B, T), bool), trunc=jnp.zeros((B, T), bool))
        if label_dim(a):  # the demonstrator's rows (agent.bc_weight, agent.critic_priv)
            batch["label"] = jnp.asarray(rng.uniform(-1, 1, (B, T + 1, label_dim(a))),
                                         jnp.float32)
        upd = jax.jit(sac.update)
        t = time.perf_counter()
        c = upd.lower(st, batch, jax.random.PRNGKey(1), 1.0).compile()
        comp = time.perf_counter() - t

        # The compiled update itself, chained as the trainer chains it: one compile per size
        # (a second, scanned copy doubled the compile time on the GPU and never finished).
        st, _ = _sync(c(st, batch, jax.random.PRNGKey(2), 1.0))
        keys = jax.random.split(jax.random.PRNGKey(3), reps)
        t = time.perf_counter()
        for k in keys:
            st, _ = c(st, batch, k, 1.0)
        _sync(st)
        sec = (time.perf_counter() - t) / reps
        prof = device_kernels(c, (st, batch, jax.random.PRNGKey(4), 1.0), n_calls=5, top=5)
        out["updates"].append(dict(size=name, embed=E, batch=B, obs=D, dtype=a.compute_dtype,
                                   critic=a.critic_network or a.network, history=a.history,
                                   attention=a.attention, optimizer=a.optimizer,
                                   ms_per_update=1000 * sec, updates_per_s=1 / sec,
                                   compile_s=comp,
                                   kernels_per_update=prof and prof.get("kernels_per_call"),
                                   busy_ms_per_update=prof and prof.get("busy_us_per_call", 0) / 1e3,
                                   top_kernels=prof and prof.get("top")))
        print(json.dumps(out["updates"][-1]), flush=True)  # a killed run keeps its rows
    for name, E, n, g in robots:
        from ctsac_jax.trainer import Trainer

        cfg = validate(Config(env=EnvConfig(worlds_per_level=16), agent=AgentConfig(
            embed=E, compute_dtype=dtype or "float32"), train=TrainConfig(
            num_envs=n, replay_capacity=max(100_000, n * 64), grad_steps=g, learning_starts=0,
            chunk_rounds=20)))
        tr = Trainer(cfg)
        ts = tr.init(jax.random.PRNGKey(0))
        t = time.perf_counter()
        c = jax.jit(tr.chunk, donate_argnums=(0,)).lower(ts, tr.bank).compile()
        comp = time.perf_counter() - t
        ts, _ = _sync(c(ts, tr.bank))  # fills the replay past warm-up
        t = time.perf_counter()
        ts, _ = _sync(c(ts, tr.bank))
        sec = time.perf_counter() - t
        out["chunks"].append(dict(size=name, embed=E, robots=n, grad_steps=g,
                                  env_steps_per_s=tr.steps_per_chunk() / sec,
                                  updates_per_s=cfg.train.chunk_rounds * g / sec,
                                  compile_s=comp))
    return out


def _time_chunk(tr, seed: int, reps: int):
    """(median seconds of a training chunk past the replay's warm-up, compile seconds)."""
    ts = tr.init(jax.random.PRNGKey(seed))
    t = time.perf_counter()
    c = tr.jit_chunk().lower(ts, tr.bank).compile()
    comp = time.perf_counter() - t
    ts, _ = _sync(c(ts, tr.bank))
    secs = []
    for _ in range(reps):
        t = time.perf_counter()
        ts, _ = _sync(c(ts, tr.bank))
        secs.append(time.perf_counter() - t)
    return float(np.median(secs)), comp


def bench_parallel(config="ctsac_gpu", overrides=(), devices=(1,), reps=5):
    """Training-chunk throughput of the plain single-device program beside the data-parallel
    one (parallel.py) on meshes of `devices` devices (1: the overhead of the sharded path
    alone). Same config, seed and world bank for every variant."""
    from ctsac_jax import config as config_mod, parallel
    from ctsac_jax.trainer import Trainer

    cfg = config_mod.validate(config_mod.apply_overrides(config_mod.load(config), [
        "train.learning_starts=0", *overrides]))
    base = Trainer(cfg)
    out = dict(device=_device_name(), parallel=[])
    for n in (0, *devices):
        tr = base if n == 0 else Trainer(cfg, bank=base.bank, mesh=parallel.make_mesh(n))
        sec, comp = _time_chunk(tr, cfg.train.seed, reps)
        row = dict(path="plain" if n == 0 else f"sharded x{n}", robots=tr.N,
                   batch=cfg.agent.batch_size, env_steps_per_s=tr.steps_per_chunk() / sec,
                   updates_per_s=cfg.train.chunk_rounds * cfg.train.grad_steps / sec,
                   ms_per_chunk=1000 * sec, compile_s=comp)
        if n:
            row["vs_plain"] = out["parallel"][0]["ms_per_chunk"] / row["ms_per_chunk"]
        out["parallel"].append(row)
        print(json.dumps(row), flush=True)
    return out


def bench_loop(config="ctsac_gpu", overrides=(), reps=3):
    """Where a training iteration's time goes at a config's own robot count and replay ratio:
    the full chunk (acting, environment, replay, curriculum, updates), the same chunk without
    updates (train.grad_steps=0), and the environment alone stepping the same robots under the
    greedy driver. The update's share is 1 - no-updates / full, the environment's env / full,
    acting with the rest of the bookkeeping the remainder."""
    from ctsac_jax import config as config_mod
    from ctsac_jax.trainer import Trainer
    from envs.nav_env import NavEnv

    cfg = config_mod.validate(config_mod.apply_overrides(config_mod.load(config), [
        "train.learning_starts=0", *overrides]))
    t = cfg.train
    iters = t.update_every * t.chunk_rounds
    out = dict(device=_device_name(), loop=[])
    base = None
    secs = {}
    for name, ov in (("full", []), ("no updates", ["train.grad_steps=0"])):
        c = config_mod.validate(config_mod.apply_overrides(cfg, ov))
        tr = Trainer(c, bank=None if base is None else base.bank)
        base = base or tr
        secs[name], comp = _time_chunk(tr, t.seed, reps)
        out["loop"].append(dict(part=name, robots=tr.N, ms_per_iteration=1000 * secs[name] / iters,
                                robot_steps_per_s=tr.steps_per_chunk() / secs[name],
                                compile_s=comp))
        print(json.dumps(out["loop"][-1]), flush=True)
    env = NavEnv(cfg.env, base.bank)
    reset = jax.jit(jax.vmap(env.reset_with, in_axes=(None, 0, None)))
    st = _sync(reset(base.bank, jax.random.split(jax.random.PRNGKey(1), base.N),
                     env.default_level_probs))

    def run(st, bank):
        def body(s, _):
            a = greedy_policy(s.obs, cfg.env)
            return jax.vmap(env.step_with, in_axes=(None, 0, 0))(bank, s, a), None
        return jax.lax.scan(body, st, None, length=iters)[0]

    g = jax.jit(run).lower(st, base.bank).compile()
    secs["env"] = _time(lambda: g(st, base.bank), reps=reps)
    full = secs["full"]
    out["loop"].append(dict(part="environment alone (greedy driver)", robots=base.N,
                            ms_per_iteration=1000 * secs["env"] / iters,
                            robot_steps_per_s=base.N * iters / secs["env"]))
    out["shares"] = dict(
        replay_ratio=cfg.agent.batch_size * t.grad_steps / (base.N * t.update_every),
        update=1 - secs["no updates"] / full, environment=secs["env"] / full,
        acting_and_bookkeeping=(secs["no updates"] - secs["env"]) / full)
    print(json.dumps(out["shares"]), flush=True)
    return out


def bench_latency(sizes=(("compact", 128), ("paper", 1024)), reps=200):
    """Batch-1 decision time of the exported torch policy on a CPU: raw 360-beam scan ->
    clustering and normalisation -> history of T states -> actor -> (v, w), one torch thread
    (a robot's control loop; more threads only add spin-up cost at batch 1)."""
    import os

    import torch

    from ctsac_jax.config import AgentConfig
    from ctsac_jax.export_to_torch import build_torch_policy_from_jax
    from ctsac_jax.sac import SAC

    threads = 1
    rows = []
    for name, E in sizes:
        a = AgentConfig(embed=E)
        sac = SAC(a, 36)
        T = a.history
        # The actor alone: SAC.init would also build the critics and optimisers (slow on a CPU).
        params = jax.jit(sac.actor_net.init)(jax.random.PRNGKey(0), jnp.zeros((1, T, 36)),
                                             jnp.zeros((1, T), jnp.int32))["params"]
        pol = build_torch_policy_from_jax(a, params)
        lat = pol.benchmark(reps=reps, threads=threads)
        rows.append(dict(size=name, embed=E, history=T, **lat))
    return dict(device=f"cpu (torch {torch.__version__}, {threads} thread, "
                       f"{os.cpu_count()} cores)", latency=rows)


def _robot_steps(env, bank, n, steps, reps):
    """(robot-steps/s, compile s, episodes ended per 1000 robot-steps) of `steps` auto-reset
    steps of n robots under greedy_policy, one jitted call."""
    cfg = env.cfg
    reset = jax.jit(jax.vmap(env.reset_with, in_axes=(None, 0, None)))
    st = _sync(reset(bank, jax.random.split(jax.random.PRNGKey(1), n), env.default_level_probs))

    def run(st, bank):
        def body(s, _):
            s = jax.vmap(env.step_with, in_axes=(None, 0, 0))(bank, s, greedy_policy(s.obs, cfg))
            return s, s.done.sum()
        return jax.lax.scan(body, st, None, length=steps)

    t = time.perf_counter()
    c = jax.jit(run).lower(st, bank).compile()
    compile_s = time.perf_counter() - t
    sec = _time(lambda: c(st, bank), reps=reps)
    _, dones = c(st, bank)
    return n * steps / sec, compile_s, 1000 * float(jnp.sum(dones)) / (n * steps)


def bench_mjx(sizes, steps=20, world=None, reps=3, json_path=None):
    """MJX vs kinematic environment on the six test worlds (robots spread over them by the
    auto-reset) or on test world `world` (1-based) alone. With json_path the figures are
    rewritten there after every row (an MJX compile takes minutes on a CPU: a run stopped by
    a timeout keeps what it measured)."""
    from envs.config import EnvConfig
    from envs.mjx_env import MjxNavEnv
    from envs.nav_env import NavEnv
    from envs.test_worlds import TEST_WORLD_NAMES, build_test_bank
    from envs.worlds import WorldBank

    cfg = EnvConfig()
    bank = build_test_bank(cfg)
    names = list(TEST_WORLD_NAMES)
    if world is not None:
        keep = {f: None if getattr(bank, f) is None else getattr(bank, f)[world - 1: world]
                for f in bank.__dataclass_fields__ if f not in ("level_start", "level_count")}
        bank = WorldBank(level_start=jnp.zeros(1, jnp.int32), level_count=jnp.ones(1, jnp.int32),
                         **keep)
        names = names[world - 1: world]
    kin = NavEnv(cfg, bank)
    mj = MjxNavEnv(cfg, bank)
    rows = []
    res = dict(device=_device_name(), worlds=names, wall_slots=mj.n_slots,
               physics_steps_per_control_step=mj.n_sub, physics_dt=mj.spec.physics_dt,
               steps_per_call=steps, mjx=rows)
    for n in sizes:
        for sim, env, b in (("kinematic", kin, bank), ("mjx", mj, mj.bank)):
            try:
                sps, comp, eps = _robot_steps(env, b, n, steps, reps)
            except Exception as e:  # e.g. out of memory at the largest count
                rows.append(dict(robots=n, sim=sim, error=str(e).splitlines()[0][:200]))
                continue
            rows.append(dict(robots=n, sim=sim, robot_steps_per_s=sps,
                             physics_steps_per_s=sps * mj.n_sub if sim == "mjx" else None,
                             compile_s=comp, episodes_per_1k_steps=eps))
            print(json.dumps(rows[-1]), flush=True)
            prev = rows[-2] if len(rows) > 1 else {}
            if sim == "mjx" and prev.get("robots") == n and prev.get("robot_steps_per_s"):
                rows[-1]["kinematic_over_mjx"] = prev["robot_steps_per_s"] / sps
            if json_path:
                with open(json_path, "w") as f:
                    json.dump(res, f, indent=1)
    return res


def bench_tracking(frictions, motor_limits):
    """Full speed ahead from rest for 1.5 s, then full speed with w = w_max for 1.5 s, in an
    empty 8 m arena: the command profile (the kinematic robot without lag or slip), the MJX
    robot's true speed and turn rate, and its wheel odometry, per physics setting."""
    from envs.config import EnvConfig
    from envs.mjx_env import MjxNavEnv, tile_physics
    from envs.worlds import bank_from_occupancy

    cfg = EnvConfig(arena_size=8.0, pairs_per_world=8, range_noise_std=(0.0, 0.0),
                    beam_dropout=(0.0, 0.0), obs_delay=(0, 0), action_delay=(0, 0), n_dynamic=0)
    g = cfg.grid_size
    occ = np.ones((g, g), bool)
    occ[2:-2, 2:-2] = False
    env = MjxNavEnv(cfg, bank_from_occupancy(cfg, occ, [(1.0, 2.0, 7.0, 7.0)], [0.0]),
                    episode_steps=1000)
    bank, combos = tile_physics(env.bank, frictions, motor_limits)
    C, n = len(combos), 15
    acts = jnp.concatenate([jnp.tile(jnp.array([[1.0, 0.0]]), (n, 1)),
                            jnp.tile(jnp.array([[1.0, 1.0]]), (n, 1))])

    def run(bank):
        st = jax.vmap(lambda w: env.reset_with(bank, jax.random.PRNGKey(0), world=w))(
            jnp.arange(C))

        def body(st, a):
            st = jax.vmap(lambda s: env.step_with(bank, s, a, auto_reset=False))(st)
            p = st.pipeline_state
            return st, (p.ref, p.robot.x, p.robot.y, p.robot.theta, p.robot.v, st.done)

        return jax.lax.scan(body, st, acts)[1]

    ref, x, y, th, odo, done = (np.asarray(a) for a in jax.jit(run)(bank))
    x0, y0 = 1.0, 2.0
    px = np.concatenate([np.full((1, C), x0), x]), np.concatenate([np.full((1, C), y0), y])
    speed = np.hypot(np.diff(px[0], axis=0), np.diff(px[1], axis=0)) / cfg.dt
    yaw_rate = np.diff(np.unwrap(np.concatenate([np.zeros((1, C)), th]), axis=0),
                       axis=0) / cfg.dt
    rows = []
    for c, (mu, tau) in enumerate(combos):
        reach = np.nonzero(speed[:n, c] >= 0.9 * cfg.v_max)[0]
        rows.append(dict(
            friction=mu, motor_limit=tau,
            ref_time_to_90pct_s=float((np.argmax(ref[:n, c, 0] >= 0.9 * cfg.v_max) + 1) * cfg.dt),
            time_to_90pct_s=float((reach[0] + 1) * cfg.dt) if len(reach) else None,
            speed_at_0p5s=float(speed[4, c]), ref_at_0p5s=float(ref[4, c, 0]),
            odometry_at_0p5s=float(odo[4, c]),
            speed_at_1p5s=float(speed[n - 1, c]),
            turn_rate_last_1s=float(yaw_rate[-10:, c].mean()),
            turn_speed_last_1s=float(speed[-10:, c].mean()),
            ended_early=bool(done[:, c].any())))
        print(json.dumps(rows[-1]), flush=True)
    return dict(device=_device_name(), physics_dt=env.spec.physics_dt,
                command="v = v_max for 1.5 s, then v = v_max, w = w_max for 1.5 s",
                v_max=cfg.v_max, w_max=cfg.w_max, tracking=rows)


GAP_FEATURES = (("min", 32), ("min", 64), ("min", 96), ("mean", 32), ("min+mean", 32),
                ("min+mean", 64), ("raw", 0))


def bench_gaps(gap: float = 1.0, poses: int = 4000) -> dict:
    """The share of poses in front of a wall from which each LiDAR feature shows its gap, by
    distance to the gap (envs/gap_view.py: the env's exact caster, gap open against closed)."""
    from envs import gap_view

    share, counts = gap_view.visible_share(GAP_FEATURES, gap=gap, n=poses)
    rows = [dict(features=k, **{f"{lo}-{hi} m": v[i] for i, (lo, hi) in enumerate(
        gap_view.BANDS)}) for k, v in share.items()]
    return dict(device=str(jax.devices()[0]), gap_m=gap, poses=int(sum(counts)),
                poses_per_band=counts, margin_m=gap_view.MARGIN, gaps=rows)


def _print(res):
    def show(rows, title):
        if not rows:
            return
        print(f"\n{title}")
        keys = [k for k in rows[0] if k != "top_kernels" and not isinstance(rows[0][k], (list, dict))]
        print(" | ".join(keys))
        for r in rows:
            print(" | ".join(f"{r.get(k):,.4g}" if isinstance(r.get(k), float) else str(r.get(k))
                             for k in keys))

    print(f"device: {res.get('device')}")
    for k in ("env", "raycast_vs_peer", "raycast", "updates", "chunks", "loop", "parallel",
              "latency", "mjx", "tracking", "gaps"):
        show(res.get(k), k)
    if res.get("shares"):
        print("shares of a training iteration: " + ", ".join(
            f"{k} {v:.3g}" for k, v in res["shares"].items()))


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m ctsac_jax.bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=("env", "raycast", "train", "loop", "parallel", "latency",
                                     "mjx", "tracking", "gaps"))
    ap.add_argument("--robots", type=int, nargs="*", default=None,
                    help="robot counts (default: 1k 4k 16k 64k on a GPU, 256 on a CPU)")
    ap.add_argument("--steps", type=int, default=None,
                    help="environment steps per timed call (default: env 100, mjx 20)")
    ap.add_argument("--world", type=int, default=None,
                    help="mjx: time on this test world (1-6) alone (default: all six)")
    ap.add_argument("--sizes", nargs="*", default=None, help="name:embed, e.g. compact:128")
    ap.add_argument("--batches", type=int, nargs="*", default=[256])
    ap.add_argument("--dtype", default=None, choices=("float32", "bfloat16"))
    ap.add_argument("--configs", nargs="*", default=[],
                    help="time the update of these configs' agents: NAME:B1,B2,... (batches)")
    ap.add_argument("--chunks", nargs="*", default=[],
                    help="training-chunk throughput: name:embed:robots:grad_steps")
    ap.add_argument("--config", default="ctsac_gpu", help="parallel: the config to time")
    ap.add_argument("--devices", type=int, nargs="*", default=[1],
                    help="parallel: mesh sizes beside the plain program")
    ap.add_argument("--set", nargs="*", default=[], metavar="SECTION.FIELD=VALUE",
                    help="parallel, loop, train --configs: config overrides")
    ap.add_argument("--friction", default="0.3,1.0", help="tracking: frictions, comma-separated")
    ap.add_argument("--motor-limit", default="0.02,1.5",
                    help="tracking: wheel torque limits in N m, comma-separated")
    ap.add_argument("--gap", type=float, default=1.0, help="gaps: the gap's width, m")
    ap.add_argument("--poses", type=int, default=4000, help="gaps: robot poses")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    gpu = jax.default_backend() != "cpu"
    sizes = [(s.split(":")[0], int(s.split(":")[1])) for s in a.sizes] if a.sizes else \
        [("compact", 128), ("paper", 1024)]
    if a.what == "env":
        res = bench_env(a.robots or ([1024, 4096, 16384, 65536] if gpu else [256]),
                        a.steps or 100)
    elif a.what == "raycast":
        res = bench_raycast(n=(a.robots or [16384 if gpu else 256])[0])
    elif a.what == "train":
        chunks = [(c.split(":")[0], int(c.split(":")[1]), int(c.split(":")[2]),
                   int(c.split(":")[3])) for c in a.chunks]
        try:
            configs = [(c.split(":")[0], [int(b) for b in c.split(":")[1].split(",")])
                       for c in a.configs]
        except (IndexError, ValueError):
            ap.error(f"--configs takes NAME:B1,B2,... with integer batches, got {a.configs}")
        if any(b < 1 for _, bs in configs for b in bs) or any(b < 1 for b in a.batches):
            ap.error("batch sizes must be positive")
        from ctsac_jax.config import ConfigError
        try:
            res = bench_train(sizes if (a.sizes or not configs) else [], a.batches, chunks,
                              a.dtype, configs=configs, overrides=a.set)
        except ConfigError as e:
            ap.error(str(e))
    elif a.what == "parallel":
        res = bench_parallel(a.config, a.set, a.devices)
    elif a.what == "loop":
        from ctsac_jax.config import ConfigError
        try:
            res = bench_loop(a.config, a.set)
        except ConfigError as e:
            ap.error(str(e))
    elif a.what == "mjx":
        if (a.steps is not None and a.steps < 1) or any(n < 1 for n in a.robots or []):
            ap.error("--steps and --robots must be positive")
        if a.world is not None and not 1 <= a.world <= 6:
            ap.error(f"--world must be a test world 1-6, got {a.world}")
        res = bench_mjx(a.robots or ([256, 1024, 4096] if gpu else [16]), a.steps or 20,
                        a.world, json_path=a.json)
    elif a.what == "tracking":
        from ctsac_jax.sim2sim import parse_values

        try:
            fr = parse_values(a.friction, "--friction", positive=False)
            ml = parse_values(a.motor_limit, "--motor-limit", positive=True)
        except ValueError as e:
            ap.error(str(e))
        res = bench_tracking(fr, ml)
    elif a.what == "gaps":
        if not (0.3 <= a.gap <= 5.0) or a.poses < 60:
            ap.error("--gap must lie in [0.3, 5] m and --poses be at least 60")
        res = bench_gaps(a.gap, a.poses)
    else:
        res = bench_latency(sizes)
    _print(res)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
