"""Motion priors (Sec. 3.3, App. B): HOI-MMFP (autoencoder + latent flow), and the TC-VAE and DiT-Full baselines.

Modules: ``config`` (typed YAML profiles), ``text`` (frozen all-MiniLM-L6-v2 with a per-string cache), ``dataset``
(features, normalization, conditioning, split), ``nn`` (conditioning MLPs, time embedding, adaLN-Zero DiT blocks,
Transformers), ``models`` (the three methods), ``ode`` (Heun / Euler), ``checkpoint``, ``train``, ``training``
(the runs that ``dsr prior train`` and ``tune-tcvae`` start), ``api`` (``Prior.load(path).sample(task_text, o0)``),
``bank``, ``metrics``, ``report``, ``commands`` (``dsr prior``).
torch is imported lazily by the submodules that need it.
"""
METHODS = ("mmfp", "tcvae", "ditfull")
