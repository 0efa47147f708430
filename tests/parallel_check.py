"""Run by tests/test_parallel.py in a process with 4 CPU devices (XLA_FLAGS set before jax is
imported): the data-parallel trainer beside the single-device one, same config and seed.
Prints one JSON line of findings; the test asserts on them."""

import json
import os
import sys

if __name__ == "__main__":  # imported by the test for OVERRIDES alone: leave its env alone
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from ctsac_jax import config as C, parallel, replay as rb_mod  # noqa: E402
from ctsac_jax.trainer import Trainer  # noqa: E402

# Goals 1-2.5 m away, reached within 1.6 m, episodes of at most 20 steps: random actions reach
# some and every first episode ends, so the curriculum advances during the warm-up (50
# iterations, no update) and its state can be compared exactly. MLP networks compile faster.
OVERRIDES = ["train.num_envs=8", "agent.batch_size=32", "train.chunk_rounds=50",
             "train.learning_starts=408", "env.goal_radius=1.6", "env.max_steps=20,20,20,20,20,20",
             "curriculum.beta=0.05", "curriculum.window=4", "curriculum.min_episodes=2",
             "curriculum.estimate=rate",  # the point estimate passes on these few episodes
             "agent.network=mlp", "agent.critic_network=mlp"]


def maxdiff(a, b):
    d = jax.tree.map(lambda x, y: float(jnp.max(jnp.abs(jnp.asarray(x, jnp.float32) - jnp.asarray(
        y, jnp.float32)))) if np.size(x) else 0.0, a, b)
    return max(jax.tree.leaves(d), default=0.0)


def main():
    cfg = C.validate(C.apply_overrides(C.load("smoke"), OVERRIDES + sys.argv[1:]))
    out = dict(devices=jax.device_count())
    plain = Trainer(cfg)
    mesh = parallel.make_mesh(4)
    shard = Trainer(cfg, bank=plain.bank, mesh=mesh)
    t1, t4 = plain.init(jax.random.PRNGKey(3)), shard.init(jax.random.PRNGKey(3))
    out["replay_shard_shape"] = list(t4.replay.obs.addressable_shards[0].data.shape)
    out["replay_shape"] = list(t4.replay.obs.shape)
    out["env_obs_shard_shape"] = list(t4.env.obs.addressable_shards[0].data.shape)
    out["params_replicated"] = all(x.sharding.is_fully_replicated
                                   for x in jax.tree.leaves(t4.agent))
    out["init_diff"] = maxdiff(t1, t4)

    # The sampler: windows gathered shard by shard equal the single-device windows.
    c1, c4 = plain.jit_chunk(), shard.jit_chunk()
    t1, s1 = c1(t1, plain.bank)  # 30 iterations of warm-up: no update yet
    t4, s4 = c4(t4, shard.bank)
    out["warmup_updates"] = [int(t1.updates), int(t4.updates)]
    out["warmup_stage"] = [int(t1.cur.stage), int(t4.cur.stage)]
    out["warmup_env_diff"] = maxdiff(t1.env, t4.env)
    out["warmup_cur_diff"] = maxdiff(t1.cur, t4.cur)
    out["warmup_replay_diff"] = maxdiff(t1.replay, t4.replay)
    W = plain.agent.window()  # transitions per replayed window: history + n_step - 1
    start, robot = rb_mod.draw(t1.replay, jax.random.PRNGKey(5), 32, W)
    w1 = rb_mod.window(t1.replay, start, robot, W)
    sampler = jax.jit(parallel.window_sampler(mesh, rb_mod.window), static_argnums=3)
    w4 = sampler(t4.replay, start, robot, W)
    out["window_exact"] = all(bool(jnp.array_equal(w1[k], w4[k])) for k in w1)
    out["window_batch_shard"] = list(w4["obs"].addressable_shards[0].data.shape)

    # The first updates: same global batch and seed, the gradient averaged over 4 devices.
    nets = lambda a: (a.actor, a.critic, a.v_target)  # noqa: E731
    upd = jax.jit(plain.agent.update)
    a1, a4 = t1.agent, jax.device_put(t1.agent, parallel.replicated(mesh))
    for i in range(3):
        k = jax.random.PRNGKey(10 + i)
        start, robot = rb_mod.draw(t1.replay, k, 32, W)
        b1 = rb_mod.window(t1.replay, start, robot, W)
        b4 = sampler(t4.replay, start, robot, W)
        n1, aux1 = upd(a1, b1, k, 0.1)
        n4, aux4 = upd(a4, b4, k, 0.1)
        if i == 0:
            out["first_update_moved"] = maxdiff(nets(a1), nets(n1))
        a1, a4 = n1, n4
    out["three_updates_diff"] = maxdiff(nets(a1), nets(a4))
    out["three_updates_loss_q"] = [float(aux1["loss_q"]), float(aux4["loss_q"])]
    p0 = jax.tree.map(jnp.copy, t1.agent)  # the chunk donates t1
    t1, s1 = c1(t1, plain.bank)
    t4, s4 = c4(t4, shard.bank)
    out["updates"] = [int(t1.updates), int(t4.updates)]
    out["param_moved"] = maxdiff(nets(p0), nets(t1.agent))
    out["param_diff"] = maxdiff(nets(t1.agent), nets(t4.agent))
    out["param_scale"] = max(float(jnp.max(jnp.abs(x))) for x in jax.tree.leaves(nets(t1.agent)))
    out["loss_q"] = [float(s1["loss_q"]), float(s4["loss_q"])]
    out["stage"] = [int(t1.cur.stage), int(t4.cur.stage)]
    out["episodes"] = [int(t1.cur.next_ticket), int(t4.cur.next_ticket)]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
