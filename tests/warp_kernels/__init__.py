"""Warp kernels (dsr.warp_kernels): parity with the torch kernels (dsr.torch_kernels) on Warp's CPU device, in
float64 and float32."""
