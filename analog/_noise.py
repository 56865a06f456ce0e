"""Circuit noise as pure functions of explicit keys: thermal, shot, kT/C and flicker (SI units).

Spectral densities are one-sided (A^2/Hz or V^2/Hz over 0 < f < inf), the convention of
circuit noise formulas (2qI, 4kTG, 4kTR) and of ``scipy.signal.welch``. A random function
takes its ``jax.random`` key first and draws nothing else; the same key gives the same
noise, under ``jit`` and ``vmap`` alike.

White noise seen through an interval average. The mean of a white process of one-sided
density S over an interval dt is its convolution with a boxcar of height 1/dt, whose power
gain |sinc(f dt)|^2 integrates over 0 < f < inf to 1/(2 dt): the *noise bandwidth* of the
averager. So the mean over dt has variance S / (2 dt). For shot noise, S = 2 q |I| gives
q |I| / dt, which is exactly the Poisson count of the N = |I| dt / q electrons crossing in
dt (var N = N, so var(q N / dt) = q |I| / dt); :func:`shot_noise` draws it in the Gaussian
approximation, good once N >> 1 (N = 6e4 for 1 nA over 10 us).

Flicker noise (thesis 3.3): the noise power in a band df at frequency f is

    dX^2 = K1 I^a / f^b df                                                          (3.3)

with process and circuit constants K1, a, b. :func:`flicker_noise` draws a time series with
that density, :func:`fit_flicker` estimates (b, c = ln K1 I^a) from a measured density by
the thesis's log-log regression (3.4)-(3.6), and :func:`flicker_rms` integrates the model
over a band in closed form, as the thesis does to get sigma_flicker.
"""

import jax
import jax.numpy as jnp
import numpy as np

from analog._checks import (
    check_finite,
    check_nonnegative,
    check_positive,
    check_positive_finite,
    concrete,
)
from analog._constants import BOLTZMANN, ELECTRON_CHARGE

_TINY_EXPONENT = 1e-8  # |(1 - b) ln(f_hi / f_lo)| below which the b = 1 series is used


def _check_count(name, n):
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ValueError(f"{name} must be a positive Python int (static under jit); got {n!r}")


# -- spectral densities --------------------------------------------------------------------


def shot_noise_psd(current_a):
    """One-sided shot-noise density 2 q |I| of a current I (A), in A^2/Hz.

    >>> round(float(shot_noise_psd(100e-9)) * 1e27, 3)  # 1e-27 A^2/Hz
    32.044
    """
    check_finite("current_a", current_a, "A")
    return 2.0 * ELECTRON_CHARGE * jnp.abs(jnp.asarray(current_a, dtype=float))


def thermal_noise_psd_current(conductance_s, temperature_k):
    """One-sided Johnson current-noise density 4 k T G of a conductance G (S), in A^2/Hz.

    >>> round(float(thermal_noise_psd_current(1e-6, 300.0)) * 1e26, 4)  # 1e-26 A^2/Hz
    1.6568
    """
    check_nonnegative("conductance_s", conductance_s, "S")
    check_positive_finite("temperature_k", temperature_k, "K")
    return 4.0 * BOLTZMANN * jnp.asarray(temperature_k, dtype=float) * conductance_s


def thermal_noise_psd_voltage(resistance_ohm, temperature_k):
    """One-sided Johnson voltage-noise density 4 k T R of a resistance R (Ohm), in V^2/Hz.

    1 kOhm at 300 K: 4.07 nV/sqrt(Hz).

    >>> round(float(jnp.sqrt(thermal_noise_psd_voltage(1e3, 300.0))) * 1e9, 3)
    4.07
    """
    check_nonnegative("resistance_ohm", resistance_ohm, "Ohm")
    check_positive_finite("temperature_k", temperature_k, "K")
    return 4.0 * BOLTZMANN * jnp.asarray(temperature_k, dtype=float) * resistance_ohm


def ktc_noise_rms(c_farad, temperature_k):
    """RMS voltage sqrt(k T / C) in V sampled onto a capacitor C (F) through any resistance.

    >>> round(float(ktc_noise_rms(1e-12, 300.0)) * 1e6, 2)  # uV on 1 pF
    64.36
    """
    check_positive_finite("c_farad", c_farad, "F")
    check_positive_finite("temperature_k", temperature_k, "K")
    return jnp.sqrt(BOLTZMANN * jnp.asarray(temperature_k, dtype=float) / c_farad)


# -- white-noise draws ---------------------------------------------------------------------


def white_noise(key, psd, dt):
    """Random deviation of the mean over dt (s) of white noise of one-sided density ``psd``.

    Gaussian with variance psd / (2 dt): the averager's noise bandwidth is 1/(2 dt) (see the
    module docstring). Broadcasts over the shapes of ``psd`` and ``dt``; the result has
    the units of sqrt(psd * Hz).

    >>> import jax
    >>> white_noise(jax.random.key(0), jnp.ones(3), 0.5).shape
    (3,)
    """
    check_nonnegative("psd", psd, "unit^2/Hz")
    check_positive_finite("dt", dt, "s")
    psd = jnp.asarray(psd, dtype=float)
    dt = jnp.asarray(dt, dtype=float)
    shape = jnp.broadcast_shapes(psd.shape, dt.shape)
    return jnp.sqrt(psd / (2.0 * dt)) * jax.random.normal(key, shape)


def shot_noise(key, current_a, dt):
    """Random deviation (A) of the mean of a current I over an interval dt (s).

    Variance q |I| / dt: the Poisson count of the |I| dt / q carriers in dt, equal to the
    2 q |I| one-sided density seen through the interval's 1/(2 dt) noise bandwidth. Gaussian
    approximation (the count is large for nA over us). Broadcasts over ``current_a``.

    >>> import jax
    >>> dI = shot_noise(jax.random.key(0), jnp.full(4, 1e-9), 1e-5)
    >>> dI.shape, bool(jnp.all(jnp.abs(dI) < 1e-10))
    ((4,), True)
    """
    return white_noise(key, shot_noise_psd(current_a), dt)


def ktc_noise(key, c_farad, temperature_k):
    """Random kT/C voltage (V) left on capacitors ``c_farad`` (F) when their switch opens.

    Gaussian, rms :func:`ktc_noise_rms`, one independent draw per element of ``c_farad``.

    >>> import jax
    >>> ktc_noise(jax.random.key(0), jnp.full(2, 1e-12), 300.0).shape
    (2,)
    """
    rms = ktc_noise_rms(c_farad, temperature_k)
    return rms * jax.random.normal(key, jnp.shape(rms))


# -- flicker noise (thesis 3.3-3.6) --------------------------------------------------------


def flicker_psd(f_hz, k1, current_a, a, b):
    """One-sided flicker density K1 |I|^a / f^b at frequencies f_hz (Hz) (3.3).

    Units: those of K1 times A^a; for a current noise K1 |I|^a / f^b is in A^2/Hz. |I| is
    used so that a negative current with a fractional exponent stays defined.

    >>> float(flicker_psd(10.0, 1e-3, 2.0, 2.0, 1.0))
    0.0004
    """
    check_positive_finite("f_hz", f_hz, "Hz")
    check_nonnegative("k1", k1)
    check_finite("current_a", current_a, "A")
    check_finite("a", a)
    check_finite("b", b)
    f_hz = jnp.asarray(f_hz, dtype=float)
    return k1 * jnp.abs(jnp.asarray(current_a, dtype=float)) ** a / f_hz**b


def flicker_rms(k1, current_a, a, b, f_lo_hz, f_hi_hz):
    """sigma_flicker: the rms of (3.3) over the band f_lo..f_hi (Hz), in closed form.

    sigma^2 = K1 |I|^a (f_hi^(1-b) - f_lo^(1-b)) / (1 - b), and K1 |I|^a ln(f_hi/f_lo) at
    b = 1; written as K1 |I|^a f_lo^(1-b) ln(r) expm1(u)/u with r = f_hi/f_lo and
    u = (1 - b) ln r so that it is smooth (and differentiable) through b = 1.

    >>> import math
    >>> round(float(flicker_rms(1.0, 1.0, 0.0, 1.0, 1.0, math.e**4)), 6)
    2.0
    """
    check_positive_finite("f_lo_hz", f_lo_hz, "Hz")
    check_positive_finite("f_hi_hz", f_hi_hz, "Hz")
    lo, hi = concrete(f_lo_hz), concrete(f_hi_hz)
    if lo is not None and hi is not None and np.any(hi <= lo):
        raise ValueError(f"f_hi_hz must be > f_lo_hz (Hz); got {hi} <= {lo}")
    check_nonnegative("k1", k1)
    check_finite("current_a", current_a, "A")
    check_finite("a", a)
    check_finite("b", b)
    f_lo_hz = jnp.asarray(f_lo_hz, dtype=float)
    log_r = jnp.log(f_hi_hz / f_lo_hz)
    u = (1.0 - jnp.asarray(b, dtype=float)) * log_r
    small = jnp.abs(u) < _TINY_EXPONENT
    u_safe = jnp.where(small, 1.0, u)
    growth = jnp.where(small, 1.0 + 0.5 * u, jnp.expm1(u_safe) / u_safe)
    level = k1 * jnp.abs(jnp.asarray(current_a, dtype=float)) ** a
    return jnp.sqrt(level * f_lo_hz ** (1.0 - b) * log_r * growth)


def flicker_noise(key, n, dt, k1, current_a, a, b):
    """A flicker-noise time series of n samples at step dt (s), density K1 |I|^a / f^b.

    Spectral shaping of white noise. Draw w[t] ~ N(0, 1), t = 0..n-1, and W = rfft(w), so
    E|W_k|^2 = n at every bin f_k = k / (n dt), k = 0..n//2. Scale each bin,
    X_k = W_k sqrt(S(f_k) / (2 dt)), with X_0 = 0, and return x = irfft(X, n).

    Normalisation: ``scipy.signal.periodogram``'s one-sided estimate of x is
    P_k = 2 dt |X_k|^2 / n at the inner bins, so E P_k = S(f_k): the draw has density S.
    Equivalently, for white S = S0 the recipe returns w sqrt(S0 / (2 dt)), variance
    S0 f_s / 2, the density's integral up to Nyquist. The series is one period of a
    circular process: its variance is E x^2 = df (sum of S(f_k) over 0 < k < n/2
    + S(f_Nyquist) / 2) with df = 1/(n dt), about the integral of S from df to 1/(2 dt);
    nothing below df (the DC bin is zero, as a measured series has its mean removed).

    The constants broadcast: the result has their broadcast shape followed by (n,). ``n``
    is a Python int (static under ``jit``).

    >>> import jax
    >>> x = flicker_noise(jax.random.key(0), 1024, 1e-3, 1e-10, 1e-7, 2.0, 1.0)
    >>> x.shape, abs(float(x.mean())) < 1e-12
    ((1024,), True)
    """
    _check_count("n", n)
    check_positive_finite("dt", dt, "s")
    check_nonnegative("k1", k1)
    check_finite("current_a", current_a, "A")
    check_finite("a", a)
    check_finite("b", b)
    params = [jnp.asarray(p, dtype=float) for p in (dt, k1, current_a, a, b)]
    batch = jnp.broadcast_shapes(*(p.shape for p in params))
    dt, k1, current_a, a, b = (p[..., None] for p in params)
    k = jnp.arange(n // 2 + 1, dtype=float)
    f = k / (n * dt)
    f_safe = jnp.where(k == 0, 1.0 / (n * dt), f)  # the DC bin is zeroed below
    density = jnp.where(k == 0, 0.0, k1 * jnp.abs(current_a) ** a / f_safe**b)
    white = jax.random.normal(key, (*batch, n))
    spectrum = jnp.fft.rfft(white, axis=-1)
    scale = jnp.sqrt(density / (2.0 * dt)).astype(spectrum.dtype)
    return jnp.fft.irfft(spectrum * scale, n, axis=-1)


def fit_flicker(f_hz, psd, *, band=None):
    """Estimate (b, c) of psd = exp(c) / f^b by log-log least squares (thesis 3.4-3.6).

    Each bin gives ln psd_j = [1, -ln f_j] [c, b]' (3.4); stacking the bins gives the
    regressor Phi = [1, -ln f] (3.6) and the over-determined system ln psd = Phi [c, b]' +
    rho (3.5), solved by least squares (the pseudoinverse). With a density (per Hz, e.g.
    ``scipy.signal.welch``) c = ln(K1 I^a); with the power per FFT bin of width df it is
    the thesis's ln(K1 I^a df). The DC bin (f = 0) is left out, as the thesis says; ``band``
    = (f_lo, f_hi) in Hz keeps only the bins where flicker noise dominates (ends included).

    This is an estimation tool on concrete data (NumPy), not a traced function.

    >>> f = np.array([1.0, 10.0, 100.0])
    >>> b, c = fit_flicker(f, 3.0 / f**1.2)
    >>> round(b, 9), round(float(np.exp(c)), 9)
    (1.2, 3.0)
    """
    f_hz = np.asarray(f_hz, dtype=float)
    psd = np.asarray(psd, dtype=float)
    if f_hz.ndim != 1 or psd.shape != f_hz.shape:
        raise ValueError(
            f"f_hz and psd must be 1-D of the same length; got shapes {f_hz.shape}, {psd.shape}"
        )
    check_finite("f_hz", f_hz, "Hz")
    check_finite("psd", psd, "unit^2/Hz")
    check_nonnegative("f_hz", f_hz, "Hz")
    keep = f_hz > 0.0
    if band is not None:
        f_lo, f_hi = band
        if not (0.0 <= f_lo < f_hi):
            raise ValueError(f"band must be (f_lo, f_hi) with 0 <= f_lo < f_hi (Hz); got {band}")
        keep &= (f_hz >= f_lo) & (f_hz <= f_hi)
    f_hz, psd = f_hz[keep], psd[keep]
    if np.unique(f_hz).size < 2:
        raise ValueError(f"need at least 2 distinct bins with f > 0 in the band; got {f_hz.size}")
    check_positive("psd", psd, "unit^2/Hz (in the fitted band)")
    phi = np.column_stack([np.ones_like(f_hz), -np.log(f_hz)])  # (3.6)
    (c, b), *_ = np.linalg.lstsq(phi, np.log(psd), rcond=None)  # (3.5)
    return float(b), float(c)
