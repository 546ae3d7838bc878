"""The deployable student (Sec. 3.4, Table 3): GRU contact / dynamics adaptation from proprioceptive history,
the teacher-initialized actor, DAgger distillation, the exportable ``DeployableStudent``. See docs/student.md."""
