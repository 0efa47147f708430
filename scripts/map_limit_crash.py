"""Compiles distinct programs and keeps them until XLA:CPU runs out of memory mappings; prints
the regions every 50 programs. Against the default limit (65,530) this takes long; the
reproduction in ctsac_jax/compiled_memory.py lowered it for one run (as root):

    echo 12000 > /proc/sys/vm/max_map_count; JAX_PLATFORMS=cpu python scripts/map_limit_crash.py
    echo 65530 > /proc/sys/vm/max_map_count

(it printed "LLVM compilation error: Cannot allocate memory" and died of a segmentation fault)."""
import jax
import jax.numpy as jnp

from ctsac_jax.compiled_memory import mapped_regions


def program(i):
    def f(x):
        for k in range(60):
            x = jnp.tanh(x @ x.T * (i + k)) + jnp.sort(x, axis=0)
        return x
    return jax.jit(f)


def main():
    held = []
    while True:
        f = program(len(held))
        f(jnp.ones((16, 16))).block_until_ready()
        held.append(f)
        if len(held) % 50 == 0:
            print(len(held), mapped_regions(), flush=True)


if __name__ == "__main__":
    main()
