"""Prior networks: shapes, adaLN-Zero identity at init, ODE solvers, rectified-flow target, checkpoints."""
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from dsr.prior.checkpoint import CheckpointError, load_checkpoint, restore_model, save_checkpoint  # noqa: E402
from dsr.prior.config import PriorConfig, config_from_dict, load_config  # noqa: E402
from dsr.prior.models import build_model, rectified_flow_pair  # noqa: E402
from dsr.prior.nn import DiTBlock, FinalLayer, timestep_embedding  # noqa: E402
from dsr.prior.ode import euler, heun, integrate  # noqa: E402


def tiny_cfg(**model) -> PriorConfig:
    cfg = PriorConfig(profile="test")
    cfg.model.d_model, cfg.model.num_layers, cfg.model.frame_patch = 32, 1, 4
    for k, v in model.items():
        setattr(cfg.model, k, v)
    return cfg.validate()


def batch(cfg, B=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    m = cfg.model
    x = torch.randn(B, m.num_frames, m.feature_dim, generator=g)
    u = torch.nn.functional.normalize(torch.randn(B, m.text_dim, generator=g), dim=-1)
    return x, u, torch.randn(B, m.o0_dim, generator=g)


@pytest.mark.parametrize("arch", [{"frame_patch": 1}, {"frame_patch": 5},
                                  {"frame_patch": 5, "decoder": "bspline", "control_points": 11},
                                  {"decoder": "bspline", "control_points": 11, "backbone": "mlp", "mlp_width": 32,
                                   "mlp_blocks": 1, "standardize_latent": True}],
                         ids=["frames_p1", "frames_p5", "bspline_transformer", "bspline_mlp"])
def test_shapes_all_methods(arch):
    cfg = tiny_cfg(**arch)
    x, u, o0 = batch(cfg)
    m = build_model("mmfp", cfg).eval()
    z = m.ae.encode(x)
    assert z.shape == (3, 16)
    assert m.ae.decode(z).shape == x.shape
    assert m.flow(z, torch.rand(3), u, o0).shape == (3, 16)
    xs, zs = m.sample(u, o0, steps=2, return_latent=True)
    assert xs.shape == x.shape and zs.shape == (3, 16)
    assert set(m.ae.loss(x)) == {"loss", "recon", "norm", "smooth"}
    v = build_model("tcvae", cfg).eval()
    mu, logvar = v.encode(x)
    assert mu.shape == logvar.shape == (3, 16)
    assert v.decode(mu, u, o0).shape == x.shape and v.sample(u, o0).shape == x.shape
    assert v.aux(mu).shape == (3, 384 + 9)
    d = build_model("ditfull", cfg).eval()
    assert d(x, torch.rand(3), u, o0).shape == x.shape
    assert d.sample(u, o0, steps=2).shape == x.shape


@pytest.mark.parametrize("backbone", ["transformer", "mlp"])
def test_bspline_decoders_output_lies_in_the_spline_space_for_any_latent(backbone):
    """Decoded trajectories are basis @ control points whatever z: projecting them onto the basis changes nothing,
    so their jerk is that of a cubic spline (bounded by the control points' third differences)."""
    from dsr.prior.nn import bspline_basis

    cfg = tiny_cfg(decoder="bspline", control_points=11, backbone=backbone, mlp_width=32, mlp_blocks=1)
    m = build_model("mmfp", cfg).eval()
    x = m.ae.decode(5.0 * torch.randn(4, 16, generator=torch.Generator().manual_seed(0))).double()
    B = bspline_basis(220, 11).double()
    proj = B @ torch.linalg.lstsq(B, x.transpose(0, 1).reshape(220, -1)).solution
    torch.testing.assert_close(proj.reshape(220, 4, -1).transpose(0, 1), x, atol=1e-4, rtol=0)


def test_latent_standardization_maps_the_codes_to_unit_scale_and_back():
    cfg = tiny_cfg(decoder="bspline", control_points=11, backbone="mlp", mlp_width=32, mlp_blocks=1,
                   standardize_latent=True)
    m = build_model("mmfp", cfg).eval()
    z = 0.1 * torch.randn(200, 16, generator=torch.Generator().manual_seed(1)) + 3.0
    m.set_latent_stats(z)
    torch.testing.assert_close(((z - m.z_mean) / m.z_std).std(0), torch.ones(16), atol=1e-5, rtol=0)
    _, u, o0 = batch(cfg, B=64)
    zs = m.sample_latent(u, o0, generator=torch.Generator().manual_seed(0), steps=2)
    # an untrained flow (velocity 0: adaLN-Zero) returns its noise, mapped back into the codes' coordinates
    assert abs(float(zs.mean()) - 3.0) < 0.05 and abs(float(zs.std()) - 0.1) < 0.02
    off = build_model("mmfp", tiny_cfg(decoder="bspline", control_points=11, backbone="mlp", mlp_width=32,
                                       mlp_blocks=1))
    off.set_latent_stats(z)
    assert float(off.z_mean.abs().max()) == 0.0 and float((off.z_std - 1).abs().max()) == 0.0


def test_pose_weight_scales_the_pose_features_share_of_the_reconstruction_loss():
    """ae.pose_weight 1 is App. B's plain MSE; at w the wrist and object features (0:18) weigh w times the
    keypoints, the weights' mean kept at 1 (an error spread evenly over the features costs the same)."""
    from dsr.data.features import FEATURE_SLICES

    cfg = tiny_cfg(decoder="bspline", control_points=11, backbone="mlp", mlp_width=32, mlp_blocks=1)
    x, _, _ = batch(cfg, B=2)
    pose = slice(0, FEATURE_SLICES["object_rot6d"].stop)
    recon = {}
    for w in (1.0, 4.0):
        cfg.ae.pose_weight = w
        torch.manual_seed(0)
        m = build_model("mmfp", cfg).eval()
        weight = m.ae.recon_weight
        assert float(weight.mean()) == pytest.approx(1.0)
        assert float(weight[pose].min() / weight[FEATURE_SLICES["keypoints"]].max()) == pytest.approx(w)
        with torch.no_grad():
            out = m.ae.loss(x, generator=torch.Generator().manual_seed(0))
            err = (m.ae.decode(m.ae.encode(x)) - x).pow(2)
        torch.testing.assert_close(out["recon"], (err * weight).mean())
        recon[w] = (out["recon"], err.mean(), err[..., pose].mean(), err[..., FEATURE_SLICES["keypoints"]].mean())
    torch.testing.assert_close(recon[1.0][0], recon[1.0][1])  # plain MSE
    _, mse, e_pose, e_kp = recon[4.0]
    n_pose, n = pose.stop, x.shape[-1]
    torch.testing.assert_close(recon[4.0][0], (4.0 * n_pose * e_pose + (n - n_pose) * e_kp) / (4.0 * n_pose + n - n_pose))


def test_adaln_zero_blocks_are_identity_at_init():
    torch.manual_seed(0)
    blk = DiTBlock(32, 4, 4.0)
    x, c = torch.randn(4, 7, 32), torch.randn(4, 32)
    assert torch.equal(blk(x, c), x)
    assert torch.equal(FinalLayer(32, 5)(x, c), torch.zeros(4, 7, 5))
    # and the whole velocity fields start at zero, for any input
    cfg = tiny_cfg()
    xb, u, o0 = batch(cfg)
    assert torch.equal(build_model("ditfull", cfg)(xb, torch.rand(3), u, o0), torch.zeros_like(xb))
    z = torch.randn(3, 16)
    assert torch.equal(build_model("mmfp", cfg).flow(z, torch.rand(3), u, o0), torch.zeros_like(z))
    # after a perturbation of the gate the block is no longer the identity (the test can fail)
    with torch.no_grad():
        blk.ada[1].bias.fill_(0.1)
    assert not torch.allclose(blk(x, c), x)


def test_heun_exact_on_field_linear_in_time():
    a, b = torch.randn(5, 3, dtype=torch.float64), torch.randn(5, 3, dtype=torch.float64)
    x0 = torch.randn(5, 3, dtype=torch.float64)
    v = lambda x, s: a + b * s[:, None]  # noqa: E731
    exact = x0 + a + 0.5 * b
    for steps in (1, 3, 50):
        assert torch.allclose(heun(v, x0, steps), exact, atol=1e-12, rtol=0)
    assert not torch.allclose(euler(v, x0, 3), exact, atol=1e-3)  # Euler is not exact here


def test_heun_second_order_on_linear_system():
    A = torch.tensor([[0.0, 1.0], [-1.0, -0.3]], dtype=torch.float64)
    x0 = torch.tensor([[1.0, 0.5]], dtype=torch.float64)
    exact = x0 @ torch.linalg.matrix_exp(A).T
    errs = [float((integrate(lambda x, s: x @ A.T, x0, n, "heun") - exact).norm()) for n in (10, 20, 40)]
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.1) and errs[1] / errs[2] == pytest.approx(4.0, rel=0.1)
    e_euler = float((integrate(lambda x, s: x @ A.T, x0, 40, "euler") - exact).norm())
    assert errs[2] < e_euler / 10
    with pytest.raises(ValueError, match="solver"):
        integrate(lambda x, s: x, x0, 2, "rk4")


def test_rectified_flow_target():
    g = torch.Generator().manual_seed(1)
    x1, x0, s = torch.randn(4, 6, 3, generator=g), torch.randn(4, 6, 3, generator=g), torch.rand(4, generator=g)
    xs, target = rectified_flow_pair(x1, x0, s)
    assert torch.allclose(xs, (1 - s)[:, None, None] * x0 + s[:, None, None] * x1)
    assert torch.allclose(target, x1 - x0)
    # the target is d x_s / d s along the path, and the path ends at the data
    h = 1e-3
    xs2, _ = rectified_flow_pair(x1, x0, s + h)
    assert torch.allclose((xs2 - xs) / h, target, atol=1e-3)
    assert torch.allclose(rectified_flow_pair(x1, x0, torch.ones(4))[0], x1)
    # integrating the exact straight field from x0 lands on x1 with Heun
    assert torch.allclose(heun(lambda x, s_: x1 - x0, x0, 7), x1, atol=1e-6)


def test_timestep_embedding():
    e = timestep_embedding(torch.tensor([0.0, 0.5, 1.0]), 256, 1000.0)
    assert e.shape == (3, 256)
    assert torch.allclose(e[0, :128], torch.ones(128)) and torch.allclose(e[0, 128:], torch.zeros(128))
    assert not torch.allclose(e[1], e[2])


def _meta(cfg, method):
    from dsr.prior.dataset import Normalizer

    norm = Normalizer(np.zeros(93), np.ones(93), np.zeros(9), np.ones(9))
    return {"method": method, "config": cfg.to_dict(), "normalizer": norm.to_dict(),
            "texts": {"pick": [1.0] + [0.0] * 383}, "task_names": {"pick": "pick"}, "task_fps": {"pick": 30.0},
            "complete": True}


@pytest.mark.parametrize("method", ["mmfp", "tcvae", "ditfull"])
def test_checkpoint_round_trip_same_outputs(tmp_path, method):
    from dsr.prior.api import Prior

    cfg = tiny_cfg()
    cfg.sample.steps = 3
    torch.manual_seed(3)
    model = build_model(method, cfg)
    with torch.no_grad():  # move the zero-initialized gates so that the outputs depend on every weight
        for p in model.parameters():
            p.add_(0.01 * torch.randn_like(p))
    path = save_checkpoint(tmp_path / "ck.pt", {**_meta(cfg, method), "model": model.state_dict()})
    a = Prior(model, load_checkpoint(path))
    b = Prior.load(path)
    o0 = np.random.default_rng(0).normal(size=(4, 9))
    xa, xb = a.sample("pick", o0, seed=5), b.sample("pick", o0, seed=5)
    assert xa.shape == (4, 220, 93)
    np.testing.assert_array_equal(xa, xb)
    assert not np.allclose(xa, a.sample("pick", o0, seed=6))  # the seed matters


def test_bad_checkpoint_and_config_mismatch(tmp_path):
    cfg = tiny_cfg()
    model = build_model("ditfull", cfg)
    good = save_checkpoint(tmp_path / "good.pt", {**_meta(cfg, "ditfull"), "model": model.state_dict()})
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="junk.pt: not a readable prior checkpoint"):
        load_checkpoint(junk)
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")
    foreign = tmp_path / "foreign.pt"
    torch.save({"state_dict": model.state_dict()}, foreign)
    with pytest.raises(CheckpointError, match="not a prior checkpoint"):
        load_checkpoint(foreign)
    with pytest.raises(CheckpointError, match="holds method 'ditfull', expected 'mmfp'"):
        load_checkpoint(good, method="mmfp")
    other = tiny_cfg(d_model=64)
    with pytest.raises(CheckpointError, match=r"config mismatch.*model\.d_model: 32 != 64"):
        load_checkpoint(good, config=other)
    # a config key this code does not know (another code version)
    d = _meta(cfg, "ditfull")
    d["config"]["model"]["attention_kind"] = "linear"
    bad = save_checkpoint(tmp_path / "newer.pt", {**d, "model": model.state_dict()})
    with pytest.raises(CheckpointError, match=r"config mismatch between checkpoint and code.*newer.pt.*unknown key\(s\) 'model.attention_kind'"):
        load_checkpoint(bad)
    # weights that do not fit the config
    wrong = save_checkpoint(tmp_path / "wrong.pt", {**_meta(tiny_cfg(d_model=64), "ditfull"), "model": model.state_dict()})
    with pytest.raises(CheckpointError, match="weights do not match the ditfull model"):
        restore_model(load_checkpoint(wrong), "wrong.pt")
    # an incomplete training run cannot be sampled from
    from dsr.prior.train import load_trained

    part = save_checkpoint(tmp_path / "part.pt", {**_meta(cfg, "ditfull"), "complete": False, "model": model.state_dict()})
    with pytest.raises(CheckpointError, match="not complete"):
        load_trained(part)


def test_config_profiles_and_validation(tmp_path):
    cpu, paper = load_config("cpu"), load_config("paper")
    assert paper.model.d_model == 256 and paper.model.frame_patch == 1 and paper.train.epochs == 1000
    assert paper.train.batch_size == 256 and paper.train.lr == 3e-4 and paper.sample.steps == 50
    assert cpu.profile == "cpu" and cpu.model.num_frames % cpu.model.frame_patch == 0
    with pytest.raises(ValueError, match="cfg: unknown key\\(s\\) 'train.epoch'"):
        config_from_dict({"train": {"epoch": 3}}, "cfg")
    with pytest.raises(ValueError, match="cfg: model.d_model: expected an int"):
        config_from_dict({"model": {"d_model": "big"}}, "cfg")
    with pytest.raises(ValueError, match="frame_patch"):
        config_from_dict({"model": {"frame_patch": 7}})
    with pytest.raises(ValueError, match="solver"):
        config_from_dict({"sample": {"solver": "rk4"}})
    with pytest.raises(ValueError, match="model.decoder: expected 'frames' or 'bspline'"):
        config_from_dict({"model": {"decoder": "spline"}})
    with pytest.raises(ValueError, match="backbone 'mlp' needs model.decoder 'bspline'"):
        config_from_dict({"model": {"backbone": "mlp"}})
    with pytest.raises(ValueError, match="control_points"):
        config_from_dict({"model": {"decoder": "bspline", "control_points": 3}})
    with pytest.raises(ValueError, match="ae.pose_weight: expected a finite weight > 0"):
        config_from_dict({"ae": {"pose_weight": 0.0}})
    assert paper.model.decoder == "frames" and paper.model.backbone == "transformer"  # App. B as written
    assert paper.ae.pose_weight == 1.0  # App. B's plain MSE
    with pytest.raises(FileNotFoundError, match="profiles"):
        load_config("nonexistent_profile")


