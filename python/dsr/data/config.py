"""Typed configuration of the data pipeline; YAML files may set any field, unknown keys are rejected."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

from dsr.config_loader import build_dataclass, read_yaml_profile

__all__ = ["AugmentConfig", "DemoConfig", "load_config"]


@dataclass
class DemoConfig:
    """The scripted demonstration generator (``dsr data demos``, dsr.data.demos)."""
    num_per_task: int = 7          #: demonstrations per task
    seed: int = 0
    yaw_range_deg: float = 30.0    #: initial object yaws spread over +/- this


@dataclass
class AugmentConfig:
    num_per_task: int = 300        #: augmented trajectories per task
    seed: int = 0
    delta_c: float = 0.22          #: first interaction: wrist-object distance below this [m]
    d_range_m: float = 0.20        #: d_x, d_y ~ U(-d, d) [m] (the prior's evaluation sweep: +/- 20 cm)
    theta_range_deg: float = 30.0  #: theta ~ U(-a, a) [deg] (the sweep: +/- 30 degrees)
    num_frames: int = 220          #: resampled length T
    reach_frames: int | None = None  #: frames of the regenerated reach at the demo's rate; None: the dropped count
    shard_size: int = 100          #: trajectories per npz shard
    symmetric_rotation: bool = True  #: random rotation about the symmetry axis for symmetric objects
    #: tasks with a target region (bowl, book): redraw a transform that carries the final object position out of
    #: the region shrunk by goal_margin_m (G moves the placement with the pick, so a reference may end outside it).
    #: The margin keeps every goal 2 cm inside, so that a prior fitted to these references, whose placements
    #: spread by about that much, still ends inside the region (task validity, docs/prior.md)
    goal_in_region: bool = True
    goal_margin_m: float = 0.02

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class DataConfig:
    demos: DemoConfig = field(default_factory=DemoConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)


def load_config(path: str | Path | None = None) -> DataConfig:
    """The defaults, overridden by a YAML file's ``demos:`` and ``augment:`` sections (a path, or a profile name
    of configs/data/; ``base:`` inheritance as in dsr.config_loader)."""
    if path is None:
        return DataConfig()
    d, p = read_yaml_profile("data", path, not_found=FileNotFoundError)
    return build_dataclass(DataConfig, d, str(p))
