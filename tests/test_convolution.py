"""The convolution sum: the numpy sum against the definition written out term by term, and
the compiled loop against the numpy sum."""
import numpy as np
import pytest

from fmu_track.convolution import Convolution
from fmu_track.kernel import build_kernel
from fmu_track.site import load_site


@pytest.fixture(scope="module")
def kernel():
    return build_kernel(load_site("kingston-site1").track(), 5e-4, phases=4, reach=3.0)


def bilinear(kernel, name, offset, source, lag):
    """h(offset, source position in the bay, lag) by bilinear interpolation of the table,
    zero outside the offsets and beyond the kernel's lags."""
    table = kernel.tables[name]
    o = (offset - kernel.offsets[0]) / (kernel.offsets[1] - kernel.offsets[0])
    if o < 0 or o >= kernel.offsets.size - 1 or not 1 <= lag <= table.shape[2]:
        return 0.0
    step = kernel.spacing / kernel.phases.size
    s = (source % kernel.spacing) / step
    i, p = int(np.floor(o)), int(np.floor(s))
    w, wp = o - i, s - p
    q = (p + 1) % kernel.phases.size
    return ((1 - wp) * ((1 - w) * table[p, i, lag - 1] + w * table[p, i + 1, lag - 1])
            + wp * ((1 - w) * table[q, i, lag - 1] + w * table[q, i + 1, lag - 1]))


def history(kernel, steps, rng):
    """Two wheels moving with a varying speed and jitter, one wheel far beyond the reach."""
    t = np.arange(steps) * kernel.dt
    x = np.stack([1.0 + 40 * t + 20 * t ** 2, 1.0 + 40 * t + 20 * t ** 2 - 2.5, 1.0 + 40 * t + 30.0], axis=1)
    x += 0.004 * rng.standard_normal(x.shape)
    f = 1e5 + 2e4 * rng.standard_normal(x.shape)
    return x, f


def test_the_numpy_sum_is_the_definition(kernel):
    rng = np.random.default_rng(7)
    steps = kernel.lags + 17  # the history buffer has wrapped
    x, f = history(kernel, steps, rng)
    conv = Convolution(kernel, 3, compiled=False)
    for n in range(steps):
        conv.push(f[n], x[n])
    receivers = np.array([x[-1, 0], x[-1, 1] + 0.3, x[-1, 0] + 2.9, x[-1, 2] - 1.0])
    for name, ahead in (("displacement", 0), ("velocity", 0), ("displacement", 1), ("displacement", 3)):
        got = conv.response(name, receivers, ahead)
        want = [sum(bilinear(kernel, name, r - x[k, j], x[k, j], steps + ahead - k) * f[k, j]
                    for k in range(steps) for j in range(3)) for r in receivers]
        assert np.allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


def test_the_compiled_loop_equals_the_numpy_sum(kernel):
    pytest.importorskip("numba")
    rng = np.random.default_rng(8)
    x, f = history(kernel, 2 * kernel.lags + 5, rng)
    plain, compiled = Convolution(kernel, 3, compiled=False), Convolution(kernel, 3, compiled=True)
    receivers = np.concatenate([x[-1], x[-1, :1] + [2.9, -2.9, 3.5, -40.0]])
    wanted = [("displacement", 0), ("velocity", 0), ("displacement", 1), ("displacement", kernel.lags + 1)]
    for n in range(x.shape[0]):
        plain.push(f[n], x[n])
        compiled.push(f[n], x[n])
        if n in (0, 3, kernel.lags - 1, x.shape[0] - 1):
            for a, b in zip(plain.responses(receivers, wanted), compiled.responses(receivers, wanted)):
                assert np.allclose(a, b, rtol=1e-12, atol=1e-12 * max(np.abs(a).max(), 1e-30))
    assert np.allclose(plain.one_step_compliance(x[-1, :2], x[-1, :2]),
                       compiled.one_step_compliance(x[-1, :2], x[-1, :2]), rtol=1e-12)


def test_a_negative_lead_is_refused(kernel):
    conv = Convolution(kernel, 1)
    conv.push([1.0], [0.0])
    with pytest.raises(ValueError, match="steps ahead"):
        conv.response("displacement", [0.0], ahead=-1)
