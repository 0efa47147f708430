"""Generalisation visible while training (issue 17, item 4): every train.val_every chunks,
train.run evaluates the current policy on

- the validation bank: train.val_worlds procedural worlds of training levels 4-6 (dead ends;
  clutter with moving discs; everything), each run from its longest stored start-goal pair
  (those levels draw pairs out to across the arena), from a key no training bank is drawn from;
- the six test worlds (envs/test_worlds.py), for the record only: they select nothing.

Both banks run in one jitted, vmapped rollout of ctsac_jax/rollout.py (`compiled_rollout`,
compiled once per run), train.val_episodes runs a world of at most train.val_max_steps steps
(0: env.eval_max_steps, the paper's 1000), with fixed keys: run r of a bank's world w uses the key
`python -m ctsac_jax.evaluate` (seed 0) gives it, so a figure changes between validations only
because the policy did, and test/T1..T6 are what evaluate reports for the same policy, runs and
steps. Fields of the chunk's record (metrics.jsonl, TensorBoard, curves.png): val/success,
val/collision, val/timeout, test/success, test/collision, test/timeout, test/T1 ... test/T6
(success per test world), val/seconds (the pass's wall-clock).

The best policy, the one with the highest val/success so far (ties keep the earlier), is kept
in RUN/best/, a policy folder (config.json, checkpoints/CHUNK with the actor alone, best.json with
its chunk and figures) that evaluate, ctsac-export and policy_io load like a run. `is_better`
reads validation fields only. The best's record travels in each checkpoint's progress and its
actor as the checkpoint's `best` item, so a resumed run keeps it, and puts RUN/best back to it
where the killed run had written a later best than the checkpoint it resumes from.

Disjointness from training: training banks are drawn from fold_in(PRNGKey(train.seed),
1000 + refresh), refresh >= 0 (trainer.bank_key); the validation bank from
fold_in(PRNGKey(0), VAL_TAG), VAL_TAG = 999, whatever the seed, so every run validates on the
same worlds and no training key equals it (two different keys can only give the same world
through a threefry collision). On top of that, train.run checks at the start and after every
bank refresh that no validation world's occupancy grid equals a training world's
(`check_disjoint`) and stops if one does.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time

import jax
import jax.numpy as jnp
import numpy as np

from envs.config import EnvConfig

VAL_LEVELS = (3, 4, 5)  # 0-based: training levels 4, 5 and 6
VAL_TAG = 999  # below the training banks' 1000 + refresh
VAL_FIELDS = ("val/success", "val/collision", "val/timeout")


def val_key():
    return jax.random.fold_in(jax.random.PRNGKey(0), VAL_TAG)


def build_validation_bank(env_cfg: EnvConfig, n_worlds: int):
    """n_worlds worlds of levels 4-6 (the later levels get the extra ones), each holding only
    its longest start-goal pair. The levels' own distance ranges apply whatever
    env.goal_distance says (a training override, as the smoke config's easy goals), and
    env.serpentine_share and env.deadend_share are not applied. Per level it generates max(share,
    env.worlds_per_level) candidates (the training bank's count: no extra compile of the
    generator) and keeps the share with the longest pairs."""
    from envs.worlds import compile_levels, generate_level, stack_bank

    # Serpentine and dead-end worlds are training recipes, as detour pairs are (those are
    # never drawn here): validation keeps the levels' own worlds, so runs with and without
    # are compared on the same ones.
    cfg = env_cfg.replace(goal_distance=(0.0, 0.0), serpentine_share=0.0, deadend_share=0.0)
    L = len(VAL_LEVELS)
    share = [n_worlds // L + (i >= L - n_worlds % L) for i in range(L)]
    n = max(max(share), cfg.worlds_per_level)
    compile_levels(VAL_LEVELS, cfg, n)
    key, parts = val_key(), []
    for lv, k in zip(VAL_LEVELS, share):
        if k == 0:
            continue
        key, sub = jax.random.split(key)
        w = {name: np.asarray(v) for name, v in generate_level(sub, lv, cfg, n).items()}
        P = w["pairs"].shape[1]
        d = np.linalg.norm(w["pairs"][..., :2] - w["pairs"][..., 2:], axis=-1)
        d = np.where(np.arange(P)[None] < w["n_pairs"][:, None], d, -np.inf)
        longest = d.argmax(1)
        keep = np.argsort(-d.max(1), kind="stable")[:k]
        keep = keep[np.isfinite(d.max(1)[keep])]
        if len(keep) < k:
            raise RuntimeError(f"validation bank: level {lv + 1} gave {len(keep)} worlds with "
                               f"a reachable goal of the {k} needed")
        pair = w["pairs"][keep, longest[keep]]
        w = {name: v[keep] for name, v in w.items()}
        w["pairs"] = np.broadcast_to(pair[:, None], w["pairs"].shape).copy()
        w["n_pairs"] = np.ones(k, np.int32)
        parts.append({name: jnp.asarray(v) for name, v in w.items()})
    return stack_bank(parts)


def _host(x):
    """A host copy of one array, of this process's first shard where it is split or copied
    over several devices (the world bank and the actor are copied whole on each)."""
    if isinstance(x, jax.Array) and not x.is_fully_addressable:
        x = x.addressable_data(0)
    return np.asarray(jax.device_get(x))


def occupancy_hashes(bank) -> set:
    occ = _host(bank.occ)
    return {hashlib.sha256(o.tobytes()).hexdigest() for o in occ}


def check_disjoint(val_hashes: set, bank, what: str):
    """Raises if a world of `bank` has the occupancy grid of a validation world."""
    shared = val_hashes & occupancy_hashes(bank)
    if shared:
        raise RuntimeError(f"{what} holds {len(shared)} of the validation worlds: validation "
                           f"would measure training worlds")


def is_better(res: dict, best: dict | None) -> bool:
    """Whether a validation result replaces the best: a higher val/success (ties keep the
    earlier). Reads the validation fields only; test-world figures never select."""
    if best is None:
        return True
    return res["val/success"] > best["val/success"]


def outcomes(out: dict, world: np.ndarray, n_val: int, test_names) -> dict:
    """The record's fields from a rollout's per-run outcomes (run i in `world[i]`; worlds
    below n_val are validation worlds, the rest the test worlds in order)."""
    res = {}
    val = world < n_val
    for prefix, sel in (("val", val), ("test", ~val)):
        for k in ("success", "collision", "timeout"):
            res[f"{prefix}/{k}"] = float((out[k][sel] > 0).mean())
    for i, name in enumerate(test_names):
        res[f"test/{name.split()[0]}"] = float((out["success"][world == n_val + i] > 0).mean())
    return res


class Validation:
    """The banks, the compiled rollout and the best policy of one training run."""

    def __init__(self, cfg, agent, run_dir: str, primary: bool = True):
        from ctsac_jax.rollout import concat_banks, run_keys
        from envs.nav_env import NavEnv
        from envs.test_worlds import TEST_WORLD_NAMES, build_test_bank

        t0, t = time.time(), cfg.train
        self.cfg, self.agent, self.primary = cfg, agent, primary
        self.runs = t.val_episodes
        self.max_steps = t.val_max_steps or cfg.env.eval_max_steps
        self.val_bank = build_validation_bank(cfg.env, t.val_worlds)
        self.test_bank = build_test_bank(cfg.env)
        self.test_names = list(TEST_WORLD_NAMES)
        self.n_val = self.val_bank.n_worlds
        self.bank = concat_banks([self.val_bank, self.test_bank])
        self.env = NavEnv(cfg.env, self.bank, episode_steps=self.max_steps)
        self.hashes = occupancy_hashes(self.val_bank)
        n_test = self.test_bank.n_worlds
        self.world = np.repeat(np.arange(self.n_val + n_test), self.runs).astype(np.int32)
        # evaluate()'s keys at seed 0: each from its world's own identity (rollout.run_keys)
        self.keys = jnp.concatenate(
            [run_keys(0, self.val_bank, w, self.runs) for w in range(self.n_val)]
            + [run_keys(0, self.test_bank, w, self.runs) for w in range(n_test)])
        p = np.asarray(self.val_bank.pairs[:, 0])
        self.distances = np.linalg.norm(p[:, :2] - p[:, 2:], axis=-1)
        self.dir = os.path.join(run_dir, "best")
        self.best = None  # the best's record: chunk, env_steps, its validation and test figures
        self.best_actor = None  # its actor, on the host
        self._rollout = None
        self.build_s = time.time() - t0

    def describe(self) -> str:
        return (f"validation: {self.n_val} worlds of levels 4-6 (goals "
                f"{self.distances.min():.0f}-{self.distances.max():.0f} m) and the "
                f"{len(self.test_names)} test worlds (record only), {self.runs} "
                f"run{'s' if self.runs > 1 else ''} each, "
                f"{self.max_steps} steps, every {self.cfg.train.val_every} chunks; built in "
                f"{self.build_s:.1f} s")

    # ---- the evaluation ---------------------------------------------------------------------
    def compile(self, actor):
        """Compiles the rollout for this actor's shapes (once per run)."""
        from ctsac_jax.rollout import compiled_rollout

        # the outcomes alone, stopping once every run has ended (issue 26: the CPU default's
        # validation worlds end long before the 1,000-step cap)
        f = compiled_rollout(self.env, self.agent, self.max_steps, self.cfg.agent.history,
                             trajectories=False)
        self._rollout = f.lower(self.bank, jnp.asarray(self.world), self._local(actor),
                                self.keys).compile()

    @staticmethod
    def _local(actor):
        """The actor on one device of this process (a mesh copies it whole on each)."""
        from ctsac_jax.parallel import local

        return local(actor)

    def rollout(self, actor) -> dict:
        """Every run's outcomes (evaluate's arrays: success, collision, timeout, steps, ...),
        run i in world self.world[i]; the same for the same actor."""
        if self._rollout is None:
            self.compile(actor)
        out, _, _ = self._rollout(self.bank, jnp.asarray(self.world), self._local(actor),
                                  self.keys)
        return {k: np.asarray(v) for k, v in jax.device_get(out).items()}

    def measure(self, actor) -> dict:
        """The record's validation and test fields for this actor."""
        return outcomes(self.rollout(actor), self.world, self.n_val, self.test_names)

    def __call__(self, actor, chunk: int, env_steps: int) -> dict:
        """Evaluates the actor after `chunk`, keeps it in RUN/best if it is the best so far;
        returns the fields for the chunk's record."""
        t0 = time.time()
        res = self.measure(actor)
        res["val/seconds"] = round(time.time() - t0, 2)
        if is_better({k: res[k] for k in VAL_FIELDS}, self.best):
            self.best = dict(chunk=int(chunk), env_steps=int(env_steps), **res)
            self.best_actor = jax.device_get(self._local(actor))
            self.write_best()
        return res

    def record(self, actor, prefix: str) -> dict:
        """Another actor's validation and test fields, each key prefixed; never the best."""
        return {prefix + k: v for k, v in self.measure(actor).items()}

    def line(self, res: dict, chunk: int) -> str:
        b = self.best
        live = (f" | live actor: val SR {res['live/val/success']:.2f}, test SR "
                f"{res['live/test/success']:.2f}" if "live/val/success" in res else "")
        return (f"validation at chunk {chunk}: val SR {res['val/success']:.2f} (collision "
                f"{res['val/collision']:.2f}) | test SR {res['test/success']:.2f} | best val SR "
                f"{b['val/success']:.2f} at chunk {b['chunk']} | {res['val/seconds']:.1f} s"
                + live)

    # ---- the best policy --------------------------------------------------------------------
    def write_best(self):
        """RUN/best: the best actor as a policy folder, replaced whole (written beside it,
        then swapped in by two renames; `_tidy` finishes a swap a kill interrupted)."""
        from ctsac_jax import policy_io

        new, old = self.dir + ".new", self.dir + ".old"
        if self.primary:
            self._tidy()
            shutil.rmtree(new, ignore_errors=True)
        policy_io.save(new, self.cfg, self.best_actor, self.best["chunk"])
        if not self.primary:
            return
        with open(os.path.join(new, "best.json"), "w") as f:
            json.dump(self.best, f, indent=1)
        if os.path.isdir(self.dir):
            os.rename(self.dir, old)
        os.rename(new, self.dir)
        shutil.rmtree(old, ignore_errors=True)

    def _tidy(self):
        old = self.dir + ".old"
        if self.primary and os.path.isdir(old):
            if os.path.isdir(self.dir):
                shutil.rmtree(old)
            else:
                os.rename(old, self.dir)

    def on_disk(self) -> dict | None:
        """RUN/best/best.json, or None."""
        self._tidy()
        path = os.path.join(self.dir, "best.json")
        return json.load(open(path)) if os.path.isfile(path) else None

    def resume(self, ckpt, step: int, record: dict | None, like_actor):
        """After restoring checkpoint `step` whose progress held the best `record` (None: no
        validation yet): takes its best back, and puts RUN/best back to it if the killed run
        wrote a later best after that checkpoint."""
        self.best, self.best_actor = record, None
        if record is None:
            if self.primary:
                shutil.rmtree(self.dir, ignore_errors=True)
            return
        try:
            item, _ = ckpt.restore_best(dict(actor=like_actor), step)
        except FileNotFoundError:  # a checkpoint of a run without validation: the record alone
            return
        self.best_actor = jax.device_get(item["actor"])
        disk = self.on_disk()
        if disk is None or disk.get("chunk") != record["chunk"]:
            self.write_best()

    def summary(self) -> dict | None:
        if self.best is None:
            return None
        return dict(self.best, policy=self.dir)
