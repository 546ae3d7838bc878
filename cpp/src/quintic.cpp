// quintic kernels: see dsr/quintic.hpp
