"""The asymmetric critic (agent.critic_priv, envs/privileged.py): the row the trainer stores
beside each transition, checked against plain NumPy, and the critics that read it while the
actor's regression reads only the demonstrator's action."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from batches import small_sac_and_labelled_batch

from ctsac_jax import config as C
from ctsac_jax.config import ConfigError
from envs import expert, path_field, privileged
from envs.nav_env import NavEnv


def _states(cfg, bank, n=24):
    env = NavEnv(cfg, bank)
    probs = jnp.full((cfg.n_levels,), 1.0 / cfg.n_levels)
    return jax.vmap(env.reset_with, in_axes=(None, 0, None))(
        bank, jax.random.split(jax.random.PRNGKey(7), n), probs).pipeline_state


def test_the_row_is_the_demonstrators_action_the_free_path_and_the_room(field_bank):
    """"label": the demonstrator's action; "state": that, the free path to the goal (m / 10)
    and the room around the robot, here against a brute-force NumPy distance to every occupied
    cell and active disc."""
    cfg, bank = field_bank
    s = _states(cfg, bank)
    act = jax.vmap(lambda x: expert.action(cfg, bank, x))(s)
    lab = jax.vmap(lambda x: privileged.row(cfg, bank, x, "label"))(s)
    row = np.asarray(jax.vmap(lambda x: privileged.row(cfg, bank, x, "state"))(s))
    np.testing.assert_array_equal(np.asarray(lab), np.asarray(act))
    np.testing.assert_array_equal(row[:, :2], np.asarray(act))
    occ = np.asarray(bank.occ)
    pos, goal = np.stack([np.asarray(s.robot.x), np.asarray(s.robot.y)], -1), np.asarray(s.goal)
    for i in range(len(pos)):
        w, p = int(s.world[i]), pos[i]
        straight = np.linalg.norm(goal[i] - p)
        path = row[i, 2] * privileged.PATH_SCALE
        assert straight - 0.3 <= path, (i, straight, path)  # no path is shorter than the line
        assert path == pytest.approx(float(path_field.lookup(
            bank.goal_path[w, int(s.pair[i])], jnp.asarray(p), cfg)), rel=1e-5)
        rows, cols = np.nonzero(occ[w])
        centres = (np.stack([cols, rows], -1) + 0.5) * cfg.cell_size
        d = np.linalg.norm(centres - p, axis=-1).min() if len(centres) else np.inf
        on = np.asarray(s.dyn_on[i] & (s.t[i] >= s.dyn_appear[i]))
        if on.any():
            disc = np.linalg.norm(np.asarray(s.dyn_pos[i]) - p, axis=-1) - np.asarray(s.dyn_rad[i])
            d = min(d, disc[on].min())
        want = np.clip(d - cfg.robot_radius, 0.0, privileged.ROOM_CAP)
        # the packed field's clearance is a lower bound in quarter cells from the cell centre
        assert want - 2 * cfg.cell_size <= row[i, 3] <= want + 1e-5, (i, want, row[i, 3])
    assert (row[:, 3] > 0).all() and (row[:, 3] < privileged.ROOM_CAP).any()


def test_the_discs_row_is_the_state_row_and_the_nearest_moving_discs(field_bank):
    """"discs": the state's four values, then per nearest active disc (by the gap to its edge)
    its centre and velocity relative to the robot in the robot's frame and a 1, zeros for the
    slots no active disc fills; here against NumPy's rotation and sort. Late in an episode
    (t past every disc's appearance) so that the levels with discs have them active, and the
    robots driving (a reset's v is 0, where a relative velocity is the disc's own)."""
    cfg, bank = field_bank
    s = _states(cfg, bank, n=48)
    s = s.replace(t=s.t + 10_000, robot=s.robot.replace(v=jnp.full_like(s.robot.v, 0.6)))
    state = np.asarray(jax.vmap(lambda x: privileged.row(cfg, bank, x, "state"))(s))
    row = np.asarray(jax.vmap(lambda x: privileged.row(cfg, bank, x, "discs"))(s))
    assert row.shape == (48, 2 + C.PRIV_EXTRA["discs"])
    np.testing.assert_array_equal(row[:, :4], state)
    K, cap = privileged.DISCS, privileged.DISC_CAP
    seen = np.zeros(K + 1, int)
    for i in range(48):
        th, v = float(s.robot.theta[i]), float(s.robot.v[i])
        p = np.array([float(s.robot.x[i]), float(s.robot.y[i])])
        rot = np.array([[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]])  # world -> robot
        on = np.asarray(s.dyn_on[i])  # t is past every appearance
        dp, dv, rad = (np.asarray(x[i], np.float64) for x in (s.dyn_pos, s.dyn_vel, s.dyn_rad))
        idx = [j for j in np.argsort(np.linalg.norm(dp - p, axis=1) - rad) if on[j]][:K]
        want = np.zeros((K, 5))
        for slot, j in enumerate(idx):
            want[slot, :2] = np.clip(rot @ (dp[j] - p), -cap, cap) / cap
            want[slot, 2:4] = rot @ (dv[j] - v * np.array([np.cos(th), np.sin(th)])) / cfg.v_max
            want[slot, 4] = 1.0
        np.testing.assert_allclose(row[i, 4:].reshape(K, 5), want, atol=1e-5, err_msg=str(i))
        seen[len(idx)] += 1
    assert seen[0] > 0 and seen[K] > 0, seen  # states with no disc and with every slot filled


def _agent_and_batch(mode, T=3, D=36, B=32):
    from ctsac_jax.sac import SAC

    a, batch = small_sac_and_labelled_batch(T, D, B, label_shape=(T + 1, 4), bc_weight=2.5,
                                            critic_priv=mode)
    return SAC(a, D), batch


def test_the_critics_read_the_row_and_the_regression_its_action_only():
    """With "state" every critic's input widens by the row's 4 values: changing the path and
    room columns moves V and Q and leaves the regression; changing only the row after the
    window (the n-step next state's) moves the Q target alone. Without the option those
    columns change nothing."""
    key, alpha = jax.random.PRNGKey(1), jnp.float32(0.1)
    out, widths = {}, {}
    for mode in ("none", "state"):
        agent, batch = _agent_and_batch(mode)
        st = agent.init(jax.random.PRNGKey(0))
        widths[mode] = max(x.shape[-2] for x in jax.tree.leaves(st.critic) if x.ndim == 3)
        other = dict(batch, label=batch["label"].at[..., 2:].add(0.7))
        after = dict(batch, label=batch["label"].at[:, -1].add(0.7))
        out[mode] = [agent._losses(st.actor, st.critic, st, b, key, alpha)[1]
                     for b in (batch, other, after)]
    assert widths["state"] - widths["none"] == 3 * 4  # the history MLP's T steps, 4 values each
    base, other, after = out["state"]
    assert abs(float(other["loss_q"]) - float(base["loss_q"])) > 1e-6
    assert abs(float(other["loss_v"]) - float(base["loss_v"])) > 1e-6
    assert float(other["loss_bc"]) == pytest.approx(float(base["loss_bc"]), rel=1e-6)
    assert abs(float(after["loss_q"]) - float(base["loss_q"])) > 1e-6
    assert float(after["loss_v"]) == pytest.approx(float(base["loss_v"]), rel=1e-6)
    for b in out["none"][1:]:
        for k in ("loss_q", "loss_v", "loss_pi"):
            assert float(b[k]) == pytest.approx(float(out["none"][0][k]), rel=1e-6), k


@pytest.mark.slow
def test_the_trainer_stores_the_row(tmp_path):
    from ctsac_jax.trainer import Trainer

    cfg = C.validate(C.apply_overrides(C.load("smoke"), [
        "train.expert_robots=3", "env.progress_path=true", "agent.bc_weight=1",
        "agent.critic_priv=state", f"train.run_dir={tmp_path}"]))
    tr = Trainer(cfg)
    ts = tr.init(jax.random.PRNGKey(0))
    want = jax.vmap(lambda s: privileged.row(cfg.env, tr.bank, s, "state"))(ts.env.pipeline_state)
    (ts2, _), _ = tr._env_iter(tr.bank, (ts, tr.zero_stats()), jax.random.PRNGKey(1))
    assert ts2.replay.label.shape[-1] == 4
    np.testing.assert_allclose(np.asarray(ts2.replay.label[0]), np.asarray(want), rtol=1e-6,
                               atol=1e-6)
    # the demonstrator's robots still drive by its action, the row's first two columns
    np.testing.assert_allclose(np.asarray(ts2.replay.action[0, :3]), np.asarray(want)[:3, :2],
                               rtol=1e-6, atol=1e-6)


@pytest.mark.fault
def test_the_option_is_checked():
    cfg = C.load("smoke")
    with pytest.raises(ConfigError, match="agent.critic_priv: must be none, label, state or discs"):
        C.validate(C.apply_overrides(cfg, ["agent.critic_priv=map"]))
    with pytest.raises(ConfigError, match="agent.critic_priv: reads the demonstrator's labels"):
        C.validate(C.apply_overrides(cfg, ["agent.critic_priv=state"]))
