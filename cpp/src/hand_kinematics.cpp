// hand_kinematics kernels: see dsr/hand_kinematics.hpp
