# `cpu` with the contact head's loss weighted 5x (distill.lambda_b: 5): the students of randomized teachers. On
# the bowl's cpu_dr_prior teachers their contact F1 under Table 9 randomization is 0.820 over three seeds
# against 0.786 at lambda_b 1 (docs/experiments.md, "Table 3 under randomization, and what the teacher reads of
# e"); the hammer's fine-tuned teachers' students score 0.843-0.856. The same settings as
# docs/table3_randomization/students_lambda_b5/student_profile.yaml, whose results are shipped beside it.
#   dsr rl distill --teacher RANDOMIZED_TEACHER_RUN --profile cpu_lb5 --threads 1
base: cpu
profile: cpu_lb5
distill: {lambda_b: 5.0}
