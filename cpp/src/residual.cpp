// residual kernels: see dsr/residual.hpp
