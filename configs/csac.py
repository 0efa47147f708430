"""CSAC (paper IV-B ablation): SAC with fully connected networks on the current state only."""

import dataclasses

from ctsac_compact import get_config as base


def get_config():
    c = base()
    return c.replace(name="csac", agent=dataclasses.replace(
        c.agent, network="mlp", history=1, mlp_hidden=(256, 256), dropout=0.0))
