// reward kernels: see dsr/reward.hpp
