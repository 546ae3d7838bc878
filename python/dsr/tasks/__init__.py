"""The tasks: one YAML file each (configs/tasks/*.yaml, or a DSR_TASKS_DIR folder), read into typed configs by
the registry; object shapes (built-in primitives or meshes) and success criteria (docs/tasks.md)."""
from dsr.tasks.config import TaskConfig, TaskConfigError, load_task_config, task_config_from_dict  # noqa: F401
from dsr.tasks.registry import TASKS, TASK_NAMES, task_file, task_names, task_spec  # noqa: F401
