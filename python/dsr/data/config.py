"""Typed configuration of the data pipeline (``dsr data demos`` and ``dsr data augment``).

Profiles: ``configs/data/<name>.yaml`` (``tiny``, ``cpu``, ``paper`` and recipes such as ``augment_5cm``), read by
dsr.config_loader with ``base:`` inheritance; a file has a ``demos:`` and an ``augment:`` section, every key
optional (the dataclass defaults, which are the ``cpu`` profile's values, fill in), unknown keys and wrong types
rejected with the dotted key named (``augment.d_range``). A data profile has no ``profile:`` key: nothing
compares it; the resolved config a command ran with is saved next to its outputs (``save_data_config``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

from dsr.config_loader import build_dataclass, plain, read_yaml_profile

__all__ = ["AugmentConfig", "DemoConfig", "DataConfig", "load_config", "save_data_config", "DATA_CONFIG_FILE"]

#: the resolved data config's file name, in ``<out>/demos/`` and ``<out>/augmented/``
DATA_CONFIG_FILE = "data_config.yaml"


@dataclass
class DemoConfig:
    """The scripted demonstration generator (``dsr data demos``, dsr.data.demos)."""
    num_per_task: int = 7          #: demonstrations per task
    seed: int = 0
    yaw_range_deg: float = 30.0    #: initial object yaws spread over +/- this
    #: std of the keypoints' sensor noise [m], i.i.d. per frame and coordinate. 0 gives the noise-free twin of the
    #: same demonstrations (the same random stream: every other draw is unchanged; the `noise_free` profile)
    keypoint_noise_m: float = 0.0005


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


def load_config(profile_or_path: str | Path | None = "cpu") -> DataConfig:
    """A shipped profile name (``tiny``, ``cpu``, ``paper``, ...: configs/data/<name>.yaml) or a YAML path ->
    DataConfig (None: the dataclass defaults, the same as ``cpu``). An unknown name raises FileNotFoundError
    listing the shipped profiles; an unknown key or a wrong type ValueError naming the dotted key."""
    if profile_or_path is None:
        return DataConfig()
    d, p = read_yaml_profile("data", profile_or_path, not_found=FileNotFoundError)
    return build_dataclass(DataConfig, d, str(p))


def save_data_config(section: str, cfg: DemoConfig | AugmentConfig, path: str | Path, profile) -> Path:
    """Writes the resolved ``section`` (``demos`` or ``augment``, with the command line's overrides applied) as
    YAML, atomically; it loads back with ``load_config(path)`` (the other section: the defaults). ``profile``:
    the profile name or path it was resolved from, named in the header."""
    import yaml

    from dsr.io_utils import atomic_write_text

    return atomic_write_text(path, f"# resolved dsr.data.config.DataConfig, section {section}: (profile {profile}, "
                                   "command-line overrides applied)\n"
                             + yaml.safe_dump({section: plain(asdict(cfg))}, sort_keys=False))
