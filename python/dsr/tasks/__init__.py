"""The five tasks: typed configs (configs/tasks/*.yaml), object shapes and success criteria (docs/tasks.md)."""
from dsr.tasks.config import (TASK_NAMES, TaskConfig, TaskConfigError, load_task_config,  # noqa: F401
                              task_config_from_dict)
