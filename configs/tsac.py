"""TSAC (paper IV-B ablation): Transformer SAC without curriculum, trained on the final level."""

import dataclasses

from ctsac_compact import get_config as base


def get_config():
    c = base()
    return c.replace(name="tsac", curriculum=dataclasses.replace(c.curriculum, mode="none"))
