"""Bad configuration, exhaustively (issue 11): every field of every section (agent, curriculum,
train, env) given a value of the wrong type, a non-finite or out-of-range value, or a wrong
name, through the `section.field=value` overrides, stops with a ConfigError of one line that
names the field, before anything compiles; so do combinations of fields that cannot work
together (a batch larger than the replay buffer, T longer than an episode, more memory than the
device has)."""

import dataclasses
import typing

import jax
import pytest

from ctsac_jax import config as C
from ctsac_jax.config import ConfigError
from envs.config import EnvConfig

SECTIONS = {"agent": C.AgentConfig, "curriculum": C.CurriculumConfig, "train": C.TrainConfig,
            "env": EnvConfig}
BASE = C.Config()  # the defaults: 1 robot, 100k transitions, T = 10, episodes of >= 300 steps

# Out-of-range values of every field (override text), for the defaults above. A field with no
# such value is listed in NO_RANGE with the reason.
OUT_OF_RANGE = {
    "agent.algo": ["ppo", ""], "agent.network": ["lstm"],
    "agent.history": ["0", "-3", "301"], "agent.embed": ["4", "0"], "agent.heads": ["0", "3"],
    "agent.enc_layers": ["-1"], "agent.dec_layers": ["0"], "agent.ff_mult": ["0"],
    "agent.dropout": ["1", "-0.1"], "agent.mlp_hidden": ["", "0,256"],
    "agent.critic_network": ["gru"], "agent.critic_hidden": ["", "512,0"],
    "agent.compute_dtype": ["float16"], "agent.attention": ["flash"], "agent.optimizer": ["sgd"], "agent.log_std_min": ["3"], "agent.log_std_max": ["-11"],
    "agent.lr": ["0", "-1e-3"], "agent.weight_decay": ["-1"], "agent.grad_clip": ["0"],
    "agent.gamma": ["1", "0", "1.5"], "agent.n_step": ["0", "65"], "agent.tau": ["0", "1.5"], "agent.target_every": ["0"],
    "agent.policy_every": ["0"], "agent.batch_size": ["0", "10000000"],
    "agent.temperature": ["fixed"], "agent.alpha0": ["-1"], "agent.alpha_decay": ["-1e-6"],
    "agent.reward_scale": ["0", "-2"], "agent.td3_hidden": ["", "0", "800,-1"],
    "agent.bc_weight": ["-1", "1"],  # 1: the labels need env.progress_path, off in BASE
    "agent.bc_turn_weight": ["-0.1", "1.5"], "agent.bc_loss": ["huber", ""],
    "agent.bc_filter": ["true"],  # needs agent.bc_weight > 0, 0 in BASE
    "agent.bc_filter_from": ["0", "7", "3"],  # 3: needs agent.bc_filter, off in BASE
    "agent.critic_priv": ["map", "state"],  # state: needs agent.bc_weight > 0, 0 in BASE
    "agent.critic_atoms": ["2", "-1", "1002"], "agent.critic_vrange": ["1", "5,5", "3,-3", "1,2,3"],
    "agent.actor_avg": ["-0.1", "1"], "agent.actor_lr_decay": ["1", "2,1,0.5", "1,2,0", "1,2,3,4"],
    "agent.td3_policy_noise": ["-0.1"], "agent.td3_noise_clip": ["-0.5"],
    "agent.td3_expl_noise": ["1", "-1,0.1", "1,0.1,0"], "agent.td3_expl_decay_steps": ["0"],
    "curriculum.mode": ["cyclic"], "curriculum.window": ["0", "10"],
    "curriculum.min_episodes": ["0", "101"], "curriculum.beta": ["0", "1.1"],
    "curriculum.stop_rate": ["0", "1.5"], "curriculum.start_stage": ["0", "7"],
    "curriculum.estimate": ["wilson", ""], "curriculum.false_pass": ["0", "1", "-0.01"],
    "train.num_envs": ["0", "-4"], "train.replay_capacity": ["5", "-1", "100000000000"],
    "train.update_every": ["0"], "train.grad_steps": ["-1"],
    "train.learning_starts": ["-1", "100001"], "train.total_env_steps": ["0"],
    "train.max_minutes": ["-1"], "train.chunk_rounds": ["0"], "train.checkpoint_every": ["0"], "train.snapshot_every": ["-1"],
    "train.seed": ["-1", "4294967296"], "train.run_dir": ["", "  "],
    "train.bank_refresh_chunks": ["-1"], "train.eval_episodes": ["-1"],
    "train.devices": ["-1", "100000"], "train.val_every": ["-1"],
    "train.val_episodes": ["0", "-2"], "train.val_worlds": ["0", "-1"],
    "train.val_max_steps": ["-1"], "train.expert_robots": ["-1", "1"],  # BASE: 1 robot
    "env.arena_size": ["2", "-20", "1000"], "env.cell_size": ["0", "0.6", "0.03"],
    "env.worlds_per_level": ["0", "100000"], "env.pairs_per_world": ["0", "20000"],
    "env.clearance": ["-0.1"], "env.goal_distance": ["1", "3,1", "-1,2"], "env.dt": ["0"],
    "env.v_max": ["0"], "env.w_max": ["-1"], "env.robot_radius": ["0", "1"],
    "env.lin_acc_max": ["0"], "env.ang_acc_max": ["0"], "env.n_beams": ["3", "20"],
    "env.max_range": ["0.05"], "env.raycast_iters": ["0", "100000"],
    "env.raycast_unroll": ["-1"], "env.n_segments": ["30", "4"],
    "env.segmentation": ["radial"], "env.lidar_features": ["max", "min+max"],
    "env.goal_radius": ["0"],
    "env.max_steps": ["300", "300,450,500,600,700,0"], "env.eval_max_steps": ["0"],
    "env.goal_dist_scale": ["0"], "env.goal_dist_clip": ["0", "-5"], "env.turn_threshold": ["-0.5"], "env.wander_delta": ["-1"],
    "env.wander_stride": ["0"], "env.wander_window": ["0"], "env.wander_min_age": ["-1"],
    "env.n_dynamic": ["-1", "33"], "env.dynamic_radius": ["0.3,0.2", "0,0.1", "1"],
    "env.dynamic_speed": ["-1,1", "0,6"], "env.dynamic_appear_steps": ["0"],
    "env.range_noise_std": ["0,2", "-1,0"], "env.beam_dropout": ["0,1.5"],
    "env.obs_delay": ["2,1", "0,51", "1"], "env.action_delay": ["-1,0"],
    "env.velocity_lag": ["0,11"], "env.slip": ["0,0.95"],
    **{f"env.lambda{i}": ["-1"] for i in range(1, 8)}, "env.lambda_progress": ["-1"],
    # detour_share 0.5: the pairs' path fields are off in BASE
    "env.detour_share": ["-0.1", "1.5", "0.5"], "env.detour_ratio": ["0.9"],
    "env.detour_levels": ["", "0", "7", "3,9"],
    "env.serpentine_share": ["-0.1", "1.5"], "env.serpentine_levels": ["", "0", "7", "6,9"],
    "env.deadend_share": ["-0.1", "1.5"], "env.deadend_levels": ["", "0", "7", "6,9"],
    "env.progress_memory_steps": ["0", "-3"],
    "env.visit_stride": ["0"], "env.visit_slots": ["0", "-2"], "env.visit_sectors": ["0"],
    "env.visit_near": ["-0.5", "5", "9"], "env.visit_radius": ["0", "-1"],
}
NO_RANGE = {
    "agent.target_entropy": "any finite target entropy is meaningful (non-finite is tested)",
    "curriculum.clear_replay_on_switch": "a bool: only its spelling can be wrong (tested)",
    "curriculum.newest_level": "a bool: only its spelling can be wrong (tested)",
    "env.progress_path": "a bool: only its spelling can be wrong (tested)",
    "env.obs_last_action": "a bool: only its spelling can be wrong (tested)",
    "env.obs_progress_memory": "a bool: only its spelling can be wrong (tested)",
    "env.obs_visit_memory": "a bool: only its spelling can be wrong (tested)",
}
WRONG_TYPE = {int: ["abc", "1.5", "", "1,2", "true"], float: ["abc", "", "1,2", "0x10"],
              bool: ["maybe", "2", ""]}
WRONG_TUPLE = {int: ["a,b", "1.5,2"], float: ["a,b", "1,x"]}
NON_FINITE = ["nan", "inf", "-inf"]


def fields():
    for sec, cls in SECTIONS.items():
        for name, typ in typing.get_type_hints(cls).items():
            yield sec, name, typ


ALL = [f"{s}.{n}" for s, n, _ in fields()]


def bad_values(field, typ):
    """(value text, why) of every bad value of a field."""
    out = [(v, "out of range") for v in OUT_OF_RANGE.get(field, [])]
    args = typing.get_args(typ)
    inner = args[0] if args else typ
    if args:  # a tuple
        out += [(v, "wrong type") for v in WRONG_TUPLE[inner]]
        if inner is float:
            out += [(f"{x},1" if i % 2 else f"0,{x}", "non-finite")
                    for i, x in enumerate(NON_FINITE)]
    else:
        out += [(v, "wrong type") for v in WRONG_TYPE.get(typ, [])]
        if typ is float:
            out += [(v, "non-finite") for v in NON_FINITE]
    return out


_COMPILES, _WATCH = [], [False]


def _listen(event, duration, **kw):
    if _WATCH[0] and "/compile/" in event:
        _COMPILES.append(event)


jax.monitoring.register_event_duration_secs_listener(_listen)


@pytest.fixture
def no_compiles():
    """The JAX tracing and XLA compilations during one test (validation must do none)."""
    _COMPILES.clear()
    _WATCH[0] = True
    yield _COMPILES
    _WATCH[0] = False


def check(overrides, field, base=BASE):
    """The ConfigError of these overrides: one line naming `field`."""
    with pytest.raises(ConfigError) as e:
        C.validate(C.apply_overrides(base, overrides))
    msg = str(e.value)
    assert "\n" not in msg and len(msg) < 1000, msg
    assert field in msg, (overrides, msg)
    return msg


def test_the_table_covers_every_field():
    assert set(OUT_OF_RANGE) | set(NO_RANGE) == set(ALL), sorted(set(ALL) ^ (
        set(OUT_OF_RANGE) | set(NO_RANGE)))
    assert not set(OUT_OF_RANGE) & set(NO_RANGE)


def test_the_defaults_and_boundaries_validate():
    C.validate(BASE)
    for ok in (["agent.history=300"], ["agent.batch_size=99990"],
               ["train.learning_starts=100000"], ["train.seed=4294967295"],
               ["env.pairs_per_world=10000"], ["env.arena_size=819.2", "env.worlds_per_level=1"],
               ["agent.target_entropy=-1e9"]):
        C.validate(C.apply_overrides(BASE, ok))


@pytest.mark.fault
@pytest.mark.parametrize("sec, name, typ", list(fields()), ids=ALL)
def test_every_bad_value_of_every_field_is_named(sec, name, typ, no_compiles):
    field = f"{sec}.{name}"
    cases = bad_values(field, typ)
    assert cases or typ is str, field
    for value, why in cases:
        msg = check([f"{field}={value}"], name)
        assert msg.startswith(f"{sec}.") or msg.startswith(field), (field, value, why, msg)
    assert not no_compiles


@pytest.mark.fault
@pytest.mark.parametrize("sec, name, typ", list(fields()), ids=ALL)
def test_every_misspelt_field_is_named(sec, name, typ):
    for lhs in (f"{sec}.{name}s", f"{sec}.{name.upper()}", f"{sec}.{name[:-1]}"):
        if lhs.split(".", 1)[1] in typing.get_type_hints(SECTIONS[sec]):
            continue
        msg = check([f"{lhs}=1"], lhs)
        assert "no such field" in msg


@pytest.mark.fault
@pytest.mark.parametrize("override, named", [
    ("robot.speed=1", "robot.speed=1"), ("embed=3", "embed=3"), ("agent.embed", "agent.embed"),
    (".embed=3", ".embed=3"), ("agent.=3", "agent."), ("Agent.embed=3", "Agent.embed=3"),
    ("agent.embed.size=3", "agent.embed.size"),
])
def test_unknown_names_are_named(override, named):
    check([override], named)


# ---- combinations -----------------------------------------------------------------------------
SMALL_REPLAY = ["train.num_envs=4", "train.replay_capacity=400", "agent.history=4",
                "train.learning_starts=0"]


@pytest.mark.fault
def test_a_batch_larger_than_the_replay_buffer():
    """4 robots x 100 rows hold 4 x (100 - T) = 384 windows of T = 4 steps."""
    C.validate(C.apply_overrides(BASE, SMALL_REPLAY + ["agent.batch_size=384"]))
    msg = check(SMALL_REPLAY + ["agent.batch_size=385"], "agent.batch_size")
    assert "384 windows" in msg and "train.replay_capacity" in msg


@pytest.mark.fault
def test_learning_that_would_never_start():
    C.validate(C.apply_overrides(BASE, SMALL_REPLAY + ["agent.batch_size=8",
                                                       "train.learning_starts=400"]))
    msg = check(SMALL_REPLAY + ["agent.batch_size=8", "train.learning_starts=401"],
                "train.learning_starts")
    assert "400 transitions" in msg


@pytest.mark.fault
def test_a_history_longer_than_the_shortest_episode():
    short = "env.max_steps=20,450,500,600,700,900"
    C.validate(C.apply_overrides(BASE, [short, "agent.history=20"]))
    msg = check([short, "agent.history=21"], "agent.history")
    assert "shortest episode" in msg and "20 steps" in msg


class FakeDevice:
    device_kind = "Fake GPU"

    def __init__(self, gib):
        self.gib = gib

    def memory_stats(self):
        return None if self.gib is None else {"bytes_limit": self.gib * 2 ** 30}


@pytest.mark.fault
@pytest.mark.parametrize("gib", [None, 16])
def test_more_robots_than_device_memory(monkeypatch, gib):
    """Replay bytes = capacity x (obs 36 + 2 + 4) x 4: 80% of a reported memory, else 64 GiB."""
    monkeypatch.setattr(jax, "devices", lambda *a: [FakeDevice(gib)])
    limit = 64 * 2 ** 30 if gib is None else 0.8 * gib * 2 ** 30
    fits = int(0.95 * limit / (42 * 4)) // 100_000 * 100_000  # transitions (world bank: 24 MB)
    robots = ["train.num_envs=100000", "agent.batch_size=256"]
    C.validate(C.apply_overrides(BASE, robots + [f"train.replay_capacity={fits}"]))
    msg = check(robots + [f"train.replay_capacity={int(1.06 * limit / (42 * 4))}"],
                "train.replay_capacity")
    assert ("64 GiB" if gib is None else "80% of the 16.0 GiB of the Fake GPU") in msg, msg


@pytest.mark.fault
def test_a_world_bank_larger_than_memory(monkeypatch):
    monkeypatch.setattr(jax, "devices", lambda *a: [FakeDevice(None)])
    msg = check(["env.worlds_per_level=100000"], "env.worlds_per_level")
    assert "world bank" in msg
    msg = check(["train.val_every=1", "train.val_worlds=1000000"], "train.val_worlds")
    assert "validation bank" in msg
    C.validate(C.apply_overrides(BASE, ["train.val_worlds=1000000"]))  # validation off


# ---- the override parser (ctsac_jax.config._coerce): ints in e-notation must be whole numbers
@pytest.mark.fault
@pytest.mark.parametrize("override", ["agent.embed=1e400", "agent.history=2.5e0"])
def test_int_fields_in_e_notation(override):
    check([override], override.split("=")[0])


def test_configs_still_validate():
    for name in ("ctsac", "ctsac_compact", "ctsac_gpu", "gpu", "csac", "tsac", "c_tsac", "td3", "smoke",
                 "cpu", "default"):
        C.validate(C.load(name))


def test_validate_is_plain_python():
    """A config validates in well under a second: it builds and compiles nothing."""
    import time

    t = time.perf_counter()
    for _ in range(20):
        C.validate(dataclasses.replace(BASE, name="x"))
    assert time.perf_counter() - t < 2.0
