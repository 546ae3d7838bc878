"""Reference trajectories for the environment: where an episode's (T, 93) reference comes from and how it is
prepared before the environment decodes it (``dsr.sim.reference``) at reset.

- :mod:`~dsr.references.samplers`: the samplers ``DexEnv`` calls at reset (a bank, the prior, demonstrations),
  ``make_reference_sampler`` for an RL config's ``references`` section, ``to_policy_rate``;
- :mod:`~dsr.references.banks`: banks of prior references for the task's initial region (``dsr rl bank``);
- :mod:`~dsr.references.filters`: the post-processing of prior references (low-pass, screen against the task's
  success criterion) and ``ReferenceRefiner``, which applies it;
- :mod:`~dsr.references.anchoring`: the object-centric re-anchoring of prior references.
"""
from dsr.references.anchoring import anchor_to_rest, task_object_radius
from dsr.references.banks import generate_task_bank, initial_o0, write_task_bank
from dsr.references.filters import ReferenceRefiner, screen_references, smooth_references
from dsr.references.samplers import BankSampler, DataSampler, PriorSampler, make_reference_sampler, to_policy_rate

__all__ = ["BankSampler", "PriorSampler", "DataSampler", "make_reference_sampler", "to_policy_rate",
           "generate_task_bank", "write_task_bank", "initial_o0", "ReferenceRefiner", "smooth_references",
           "screen_references", "anchor_to_rest", "task_object_radius"]
