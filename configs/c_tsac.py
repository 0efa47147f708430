"""C-TSAC (paper IV-B ablation): switching curriculum, the current level only, no review."""

import dataclasses

from ctsac_compact import get_config as base


def get_config():
    c = base()
    return c.replace(name="c_tsac", curriculum=dataclasses.replace(c.curriculum, mode="switch"))
