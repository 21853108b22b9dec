"""NGnet features (eqs. 2–3), the jittered grid, and the original .dat format."""

import hashlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dcob_jax.dcob import nearest_bf_distances
from dcob_jax.ngnet import features, jittered_grid, log_gaussians, make_basis_set, to_device
from dcob_jax.bf import format_ngnet, load_ngnet, parse_ngnet, save_ngnet, units_from_basis

X_S = (-0.80, 0.10)
X_G = (0.75, 0.00)


def _np_features(mu, inv_sigma, x):
    """float64 NumPy reference of eq. 3 with the full normalised densities."""
    d = mu.shape[1]
    diff = x[None, :] - mu
    quad = np.einsum("ki,kij,kj->k", diff, inv_sigma, diff)
    logdet = np.linalg.slogdet(inv_sigma)[1]
    log_g = -0.5 * d * np.log(2 * np.pi) + 0.5 * logdet - 0.5 * quad
    w = np.exp(log_g - log_g.max())
    return w / w.sum(), log_g


@pytest.fixture(scope="module")
def ref_basis(reference_dat):
    return load_ngnet(reference_dat).basis_set()


def test_reference_file_load_checks(reference_dat):
    # navigation.md §9.3
    with open(reference_dat, "rb") as f:
        assert hashlib.sha256(f.read()).hexdigest() == (
            "cdbfd41e5b62ca3946adb291b5b8d3ba598b0985bf17fcf9c26deffd4a7c3c22")
    u = load_ngnet(reference_dat)
    assert u.mu.shape == (64, 2) and u.inv_sigma.shape == (64, 2, 2)
    assert u.wt.shape == (64, 2, 5) and np.all(u.wt == 0)
    np.testing.assert_allclose(u.sig2, 1e-12, rtol=1e-12)
    np.testing.assert_allclose(u.mu.sum(0), [0.086460332706, -0.085213604330], atol=1e-11)
    np.testing.assert_allclose(np.trace(u.inv_sigma, axis1=1, axis2=2).sum(), 13016.841957260, rtol=1e-12)
    np.testing.assert_allclose(u.inv_sigma[:, 0, 1].sum(), 232.988591088, rtol=1e-10)
    np.testing.assert_allclose(u.mu[0], [-1.1136150813957748, -1.0602231361485195], rtol=1e-15)
    b = u.basis_set()
    np.testing.assert_allclose(2 * b.half_logdet_inv[0], 9.427160607, atol=1e-9)


def test_dat_round_trip_exact(reference_dat, tmp_path):
    u = load_ngnet(reference_dat)
    path = tmp_path / "copy.dat"
    save_ngnet(path, u)
    v = load_ngnet(path)
    for a, b in [(u.mu, v.mu), (u.inv_sigma, v.inv_sigma), (u.wt, v.wt), (u.sig2, v.sig2)]:
        assert np.array_equal(a, b)
    # the writer follows the reference layout: two spaces per level, one token per line
    text = path.read_text().splitlines()
    assert text[0] == "  TGaussianUnit 0" and text[1] == "    Wt" and text[2] == "      rows 2"
    assert text[-1] == "end"


def test_dat_round_trip_21d(tmp_path):
    rng = np.random.default_rng(0)
    a = rng.normal(size=(5, 21, 21))
    inv = np.einsum("kij,klj->kil", a, a) + 21 * np.eye(21)
    u = units_from_basis(make_basis_set(rng.normal(size=(5, 21)), inv),
                         wt=rng.normal(size=(5, 21, 27)), sig2=rng.uniform(size=5))
    path = tmp_path / "h.dat"
    save_ngnet(path, u)
    v = load_ngnet(path, dim=21)
    assert v.wt.shape == (5, 21, 27) and v.mu.shape == (5, 21) and v.inv_sigma.shape == (5, 21, 21)
    assert np.array_equal(u.inv_sigma, v.inv_sigma) and np.array_equal(u.wt, v.wt)


@pytest.mark.parametrize("text, message", [
    ("TGaussianUnit 0 mu dim1 2 val 0 1 val 1 2 end end end", "no 'invSigma'"),
    ("TGaussianUnit 1 end end", "unit index 1, expected 0"),
    ("TGaussianUnit 0 mu dim1 1 val 0 1 end invSigma rows 1 cols 1 row 0 1 end end "
     "TGaussianUnit 1 mu dim1 2 val 0 1 val 1 2 end invSigma rows 2 cols 2 row 0 1 0 row 1 0 1 end end end",
     "dimension 2, unit 0 has 1"),
    ("TGaussianUnit 0 mu dim1 1 val 0 x end", "expected a number"),
    ("TGaussianUnit 0 mu dim1 1 val 0 1 end invSigma rows 1 cols 1 row 0 -1 end end end", None),
])
def test_bad_files(text, message):
    if message is None:  # parses, but the covariance is not positive definite
        with pytest.raises(ValueError, match="not positive definite"):
            parse_ngnet(text).basis_set()
        return
    with pytest.raises(ValueError, match=message):
        parse_ngnet(text)


def test_file_of_wrong_dimension(reference_dat):
    with pytest.raises(ValueError, match="bf_file.*dimension 2.*needs dimension 21"):
        load_ngnet(reference_dat, dim=21)


def test_features_reference_vectors(ref_basis):
    # navigation.md §13.1
    with jax.enable_x64(True):
        b = to_device(ref_basis, jnp.float64)
        f = jax.jit(features)
        phi = np.asarray(f(b, jnp.array(X_S, jnp.float64)))
        order = np.argsort(-phi)[:5]
        assert list(order) == [33, 32, 41, 25, 26]
        np.testing.assert_allclose(phi[order], [0.932675, 0.033405, 0.018847, 0.012375, 0.001717], atol=1e-6)
        assert abs(phi.sum() - 1) < 1e-12
        lg = np.asarray(jax.jit(log_gaussians)(b, jnp.array(X_S, jnp.float64)))
        np.testing.assert_allclose(lg[33], 2.699977, atol=1e-6)
        phi_g = np.asarray(f(b, jnp.array(X_G, jnp.float64)))
        assert list(np.argsort(-phi_g)[:3]) == [38, 30, 29]
        np.testing.assert_allclose(np.sort(phi_g)[::-1][:3], [0.726521, 0.216754, 0.052892], atol=1e-6)


def test_features_match_float64_numpy_in_21d():
    rng = np.random.default_rng(1)
    k, d = 50, 21
    a = rng.normal(size=(k, d, d)) * rng.uniform(0.1, 10, size=(k, 1, d))
    inv = np.einsum("kij,klj->kil", a, a) + 1e-3 * np.eye(d)
    mu = rng.normal(size=(k, d)) * 3
    basis = make_basis_set(mu, inv)
    b32 = to_device(basis, jnp.float32)
    f = jax.jit(features)
    for scale in (0.1, 1.0, 30.0):  # far from every centre, the densities all underflow
        x = rng.normal(size=d) * scale
        ref, log_g = _np_features(mu, inv, x)
        phi = np.asarray(f(b32, jnp.asarray(x, jnp.float32)))
        assert np.all(np.isfinite(phi))
        assert abs(phi.sum() - 1) < 1e-5
        np.testing.assert_allclose(phi, ref, atol=2e-5)
    assert np.max(log_g) < -100  # the last state really was in the underflow regime of exp


def test_features_vmap_over_states_sums_to_one(ref_basis):
    b = to_device(ref_basis)
    xs = jax.random.uniform(jax.random.PRNGKey(0), (1000, 2), minval=-1.2, maxval=1.2)
    phi = jax.jit(jax.vmap(features, in_axes=(None, 0)))(b, xs)
    np.testing.assert_allclose(np.asarray(phi.sum(1)), 1.0, atol=1e-6)
    assert np.all(np.asarray(phi) >= 0)


def test_determinant_term_matters():
    # two units centred at the same point with different widths: φ is not (½, ½)
    mu = np.zeros((2, 2))
    inv = np.stack([np.eye(2), 100 * np.eye(2)])
    phi = np.asarray(features(to_device(make_basis_set(mu, inv)), jnp.zeros(2)))
    np.testing.assert_allclose(phi, [1 / 101, 100 / 101], rtol=1e-5)


def test_jittered_grid_properties():
    b = jittered_grid(0)
    g = -1.1 + 2.2 * np.arange(8) / 7
    rows, cols = np.divmod(np.arange(64), 8)
    assert np.all(np.abs(b.mu[:, 0] - g[cols]) <= 0.05)
    assert np.all(np.abs(b.mu[:, 1] - g[rows]) <= 0.05)
    diag = np.stack([b.inv_sigma[:, 0, 0], b.inv_sigma[:, 1, 1]])
    assert np.all((diag >= 50) & (diag <= 150))
    assert np.all(np.abs(b.inv_sigma[:, 0, 1]) <= 45)
    assert np.all(np.linalg.eigvalsh(b.inv_sigma)[:, 0] >= 35)
    outside = np.any(np.abs(b.mu) > 1, axis=1)
    assert outside.sum() == 28
    assert np.array_equal(b.mu, jittered_grid(0).mu)  # seeded
    assert not np.array_equal(b.mu, jittered_grid(1).mu)


def test_jittered_grid_statistics_match_reference():
    # navigation.md §9.2: the reference file lies inside the generated sets' 95 % ranges;
    # conversely most generated sets fall inside those ranges
    inside = 0
    for seed in range(40):
        b = jittered_grid(seed)
        dn = nearest_bf_distances(b, "l2")
        sl = b.sqrt_lmax
        ok = (0.269 <= dn.mean() <= 0.282 and 0.218 <= dn.min() <= 0.242 and 0.318 <= dn.max() <= 0.376
              and 0.083 <= sl.min() <= 0.094 and 0.155 <= sl.max() <= 0.169)
        inside += ok
    assert inside >= 28  # about 0.95**5 ≈ 77 % expected if the statistics were independent


def test_bad_basis_inputs():
    with pytest.raises(ValueError, match="inv_sigma: expected shape"):
        make_basis_set(np.zeros((3, 2)), np.zeros((3, 3, 3)))
    with pytest.raises(ValueError, match="unit 1 is not positive definite"):
        make_basis_set(np.zeros((2, 2)), np.stack([np.eye(2), -np.eye(2)]))
    with pytest.raises(ValueError, match="seed"):
        jittered_grid(-1)


def test_format_is_parseable_text(ref_basis):
    text = format_ngnet(units_from_basis(ref_basis))
    assert text.count("TGaussianUnit") == 64
