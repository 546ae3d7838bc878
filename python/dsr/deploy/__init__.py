"""Deployment runtime (docs/deploy.md): deployable policies, the 20 Hz runtime, 1 kHz streaming, the safety
layer, move-to-start, export, the driver interface and a simulated robot."""
