// arm_kinematics kernels: see dsr/arm_kinematics.hpp
