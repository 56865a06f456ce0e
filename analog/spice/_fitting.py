"""Fitting the behavioural blocks to DC sweeps (SPICE or measured) with :func:`analog.fit`.

The fitted quantities are the blocks' own parameters: tail currents, kappa, offsets, the
kappa(V_g) slope and the tail's Early voltage for the pairs and shapers; the input-1
normalisation I_x, the core kappa, the core-pair offsets and the offset currents for the
multiplier. Each enters the optimiser as a dimensionless knob u (starting at 1, moved by
``analog.fit`` with its relative scale, so d = u - 1 is the optimiser's z) mapped to the
physical value so that every step is well conditioned and every value stays valid:

- ``positive``: p = p0 exp(d) (currents);
- ``unit``: p = sigmoid(logit(p0) + d) (kappa stays in (0, 1));
- ``shift``: p = p0 + step d (offsets, kappa slope; ``step`` is the natural size);
- ``conductance``: 1 / V_A = 1 / V_A0 + step d (a signed Early voltage that may be ideal:
  1/V_A passes smoothly through 0).

The loss is the mean squared error in fractions of full scale plus a weak Gaussian prior
on the second-order terms (offsets, kappa slope, Early conductance, offset currents):
``PRIOR_WEIGHT^2 sum((p - p0) / prior)^2``, so a term moves one prior width only where that
lowers the mean squared error by 1e-6 (0.1 % of full scale, squared). Without it the
shapers' fits drift to unphysical values (Early voltages of -0.2 V, 40 mV offsets in an
offset-free circuit) that trade one term's error against another's for ever smaller gains.

Errors are fractions of full scale, the largest |output current| of the data:
``rms_rel = sqrt(mean((I_model - I_data)^2)) / FS`` and ``max_rel = max|.| / FS``.
"""

from collections.abc import Callable
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from analog._constants import thermal_voltage
from analog._diffpair import DiffPair
from analog._fit import fit
from analog._gilbert import GilbertMultiplier
from analog._shaper import CosineShaper, SineShaper, TanhSumShaper
from analog.spice._errors import FitError
from analog.spice._newton import damped_newton

TINY_CONDUCTANCE = 1e-6  # 1/V: the start of an ideal (infinite) Early voltage, V_A = 1 MV
PRIOR_WEIGHT = 1e-3
DEFAULT_STEPS = 200
DEFAULT_MAX_RMS = 0.05  # a fit worse than 5 % of full scale RMS is reported as a failure
# Converged: over the last 10 steps the loss changed by less than RTOL of itself or ATOL.
# The damped Newton steps never raise the loss and stall only where no step improves it.
RTOL = 1e-4
ATOL = 1e-14


class Knob(NamedTuple):
    """One fitted parameter: its report name, where it lives, how it moves, its prior.

    ``prior`` is the prior's width in the parameter's own units (in 1/V for the Early
    conductance; in units of d for ``positive`` and ``unit`` knobs); None: no prior.
    """

    name: str
    get: Callable[[Any], Any]
    kind: str
    step: float = 1.0
    prior: float | None = None


class Errors(NamedTuple):
    """Model-vs-data error, in fractions of full scale (the data's largest |current|)."""

    rms_rel: float
    max_rel: float
    full_scale_a: float


class FitReport(NamedTuple):
    """A fit: the block before and after, both errors, the fitted parameters."""

    kind: str
    before: Any
    after: Any
    errors_before: Errors
    errors_after: Errors
    params: dict
    converged: bool
    history: np.ndarray


def _physical(knob, p0, u):
    d = u - 1.0
    if knob.kind == "positive":
        return p0 * jnp.exp(d)
    if knob.kind == "unit":
        return jax.nn.sigmoid(jnp.log(p0) - jnp.log1p(-p0) + d)
    if knob.kind == "shift":
        return p0 + knob.step * d
    if knob.kind == "conductance":
        g0 = jnp.where(jnp.isinf(p0), TINY_CONDUCTANCE, 1.0 / p0)
        return 1.0 / (g0 + knob.step * d)
    raise ValueError(f"unknown knob kind {knob.kind!r}")


def _early_modelled(block):
    """``block`` with its ideal tails (``early_voltage=None``) given V_A = inf, so that the
    Early voltage is a parameter to fit and report."""
    if isinstance(block, DiffPair | TanhSumShaper):
        return block.with_early_voltage()
    return block


def _apply(block, knobs, values):
    leaves = tuple(
        _physical(k, jnp.asarray(k.get(block), dtype=float), v)
        for k, v in zip(knobs, values, strict=True)
    )
    return eqx.tree_at(lambda b: tuple(k.get(b) for k in knobs), block, leaves)


def _penalty(knobs, values):
    total = 0.0
    for k, v in zip(knobs, values, strict=True):
        if k.prior is not None:
            size = k.step if k.kind in ("shift", "conductance") else 1.0
            total = total + jnp.sum((size * (v - 1.0) / k.prior) ** 2)
    return PRIOR_WEIGHT**2 * total


# --- what each block is called with, and which of its parameters are fitted ---------------

# Prior widths: offsets of the order of threshold mismatch (A_VT / sqrt(WL) ~ 4 mV at
# 3.6 um); kappa varying by 0.05 per volt (Fig. 6.6's spread over the 1-2.25 V range);
# Early voltages of 100 V and more (long tail devices); offset currents ~1 % of the bias.
PRIOR_OFFSET_V = 5e-3
PRIOR_SLOPE = 0.05
PRIOR_G = 1e-2
PRIOR_I_IN = 1e-9
PRIOR_I_OUT = 1e-10


def predict(block, inputs, *, v_minus=None):
    """The block's output current in A for sweep inputs of shape (N, n_inputs)."""
    x = jnp.asarray(inputs, dtype=float)
    if isinstance(block, DiffPair):
        if v_minus is None:
            raise ValueError("a differential pair needs v_minus (V), its reference input")
        return block(x[:, 0], v_minus)
    if isinstance(block, TanhSumShaper):
        return block(x[:, 0])
    if isinstance(block, GilbertMultiplier):
        return block(x[:, 0], x[:, 1])
    raise TypeError(f"cannot fit {type(block).__name__}")


def default_knobs(block):
    """The parameters fitted by default for ``block`` (see the module docstring)."""
    if isinstance(block, DiffPair):
        return (
            Knob("i_bias_a", lambda b: b.i_bias, "positive"),
            Knob("kappa", lambda b: b.kappa, "unit"),
            Knob("v_offset_v", lambda b: b.v_offset, "shift", 1e-2, PRIOR_OFFSET_V),
            Knob("kappa_slope_per_v", lambda b: b.kappa_slope, "shift", 0.1, PRIOR_SLOPE),
            Knob("early_voltage_v", lambda b: b.early_voltage, "conductance", 1e-2, PRIOR_G),
        )
    if isinstance(block, TanhSumShaper):
        knobs = (
            Knob("i_bias_a", lambda b: b.pairs.i_bias, "positive"),
            Knob("kappa", lambda b: b.pairs.kappa, "unit"),
            Knob("v_offset_v", lambda b: b.pairs.v_offset, "shift", 1e-2, PRIOR_OFFSET_V),
            Knob("kappa_slope_per_v", lambda b: b.pairs.kappa_slope, "shift", 0.1, PRIOR_SLOPE),
            Knob("early_voltage_v", lambda b: b.pairs.early_voltage, "conductance", 1e-2, PRIOR_G),
        )
        if block.has_sink:
            knobs += (Knob("i_sink_a", lambda b: b.i_sink, "positive"),)
        return knobs
    if isinstance(block, GilbertMultiplier):
        # Only differences of the gate offsets matter (v_offset_in - v_offset_core[k]), and
        # I_y only through them, so v_offset_in and i_y stay as designed.
        return (
            Knob("i_x_a", lambda b: b.i_x, "positive"),
            Knob("kappa_core", lambda b: b.kappa_core, "unit"),
            Knob("v_offset_core_v", lambda b: b.v_offset_core, "shift", 1e-3, PRIOR_OFFSET_V),
            Knob("i_offset_1_a", lambda b: b.i_offset_1, "shift", 1e-10, PRIOR_I_IN),
            Knob("i_offset_2_a", lambda b: b.i_offset_2, "shift", 1e-10, PRIOR_I_IN),
            Knob("i_offset_out_a", lambda b: b.i_offset_out, "shift", 1e-11, PRIOR_I_OUT),
        )
    raise TypeError(f"cannot fit {type(block).__name__}")


def kind_of(block):
    if isinstance(block, DiffPair):
        return "diff_pair"
    if isinstance(block, CosineShaper):
        return "cosine_shaper"
    if isinstance(block, SineShaper | TanhSumShaper):
        return "sine_shaper"
    if isinstance(block, GilbertMultiplier):
        return "gilbert"
    raise TypeError(f"no block kind for {type(block).__name__}")


def parameters(block, knobs=None):
    """The fitted parameters of ``block`` as plain numbers (lists for per-pair values)."""
    block = _early_modelled(block)
    knobs = default_knobs(block) if knobs is None else knobs
    out = {}
    for k in knobs:
        value = np.asarray(k.get(block), dtype=float)
        out[k.name] = value.tolist() if value.ndim else float(value)
    return out


def model_errors(block, sweep, *, v_minus=None):
    """RMS and max of model - data, in fractions of the data's full scale."""
    data = np.asarray(sweep.output_a, dtype=float)
    model = np.asarray(predict(block, sweep.inputs, v_minus=v_minus))
    full_scale = float(np.max(np.abs(data)))
    err = (model - data) / full_scale
    return Errors(
        rms_rel=float(np.sqrt(np.mean(err**2))),
        max_rel=float(np.max(np.abs(err))),
        full_scale_a=full_scale,
    )


def fit_sweep(
    block,
    sweep,
    *,
    v_minus=None,
    knobs=None,
    steps=DEFAULT_STEPS,
    max_rms=DEFAULT_MAX_RMS,
    optimizer=None,
    rtol=RTOL,
    atol=ATOL,
    strict=True,
) -> FitReport:
    """Fit ``block``'s parameters (``knobs``; :func:`default_knobs` when omitted) to a sweep.

    The loss is the mean squared error in fractions of full scale plus the knobs' priors;
    the loop is :func:`analog.fit`, with the damped Newton transformation of
    :mod:`analog.spice._newton` unless ``optimizer`` (any optax optimiser) is given.

    A pair's kappa slope is referred to its ``v_kappa_ref``: set that to the reference
    input (``v_minus``; each shaper pair's ``v_ref``) so that ``kappa`` stays the gain at
    the centre of the transition and the slope only bends it.

    Raises:
        FitError: the loss did not settle within ``steps``, came out non-finite, or the fit
            leaves more than ``max_rms`` RMS error (the model does not describe the data).
            With ``strict=False`` only a non-finite loss raises; the report's
            ``converged`` says the rest (benches record it rather than stop).
    """
    block = _early_modelled(block)
    knobs = default_knobs(block) if knobs is None else tuple(knobs)
    x = jnp.asarray(sweep.inputs, dtype=float)
    y = jnp.asarray(sweep.output_a, dtype=float)
    full_scale = jnp.max(jnp.abs(y))
    start = {k.name: jnp.ones_like(jnp.asarray(k.get(block), dtype=float)) for k in knobs}

    def to_block(values):
        return _apply(block, knobs, tuple(values[k.name] for k in knobs))

    def loss(values):
        out = predict(to_block(values), x, v_minus=v_minus)
        mse = jnp.mean(((out - y) / full_scale) ** 2)
        return mse + _penalty(knobs, tuple(values[k.name] for k in knobs))

    result = fit(
        start,
        loss,
        lambda v: tuple(v[k.name] for k in knobs),
        steps=steps,
        optimizer=damped_newton() if optimizer is None else optimizer,
        rtol=rtol,
        atol=atol,
    )
    after = to_block(result.model)
    before_err = model_errors(block, sweep, v_minus=v_minus)
    after_err = model_errors(after, sweep, v_minus=v_minus)
    what = f"fitting {kind_of(block)} to {len(y)} points"
    if not np.isfinite(after_err.rms_rel):
        raise FitError(f"{what}: the loss became non-finite (NaN); check the data")
    if strict and not result.converged:
        last = result.history[-11:]
        raise FitError(
            f"{what}: the fit did not converge in {steps} steps (loss still moving: "
            f"{last[0]:.3g} -> {last[-1]:.3g}); rms_rel {after_err.rms_rel:.3g} is not a result"
        )
    if strict and max_rms is not None and after_err.rms_rel > max_rms:
        raise FitError(
            f"{what}: converged to rms_rel {after_err.rms_rel:.3g} > {max_rms:g} of full scale; "
            "the model does not describe this data (wrong block, units or sweep?)"
        )
    return FitReport(
        kind=kind_of(block),
        before=block,
        after=after,
        errors_before=before_err,
        errors_after=after_err,
        params=parameters(after, knobs),
        converged=result.converged,
        history=result.history,
    )


# --- starting points for data from anywhere ------------------------------------------------


def zero_crossing(v, i):
    """The input voltage where the current changes sign (linear interpolation), or None."""
    order = np.argsort(v)
    v, i = np.asarray(v)[order], np.asarray(i)[order]
    idx = np.nonzero(np.signbit(i[:-1]) != np.signbit(i[1:]))[0]
    if idx.size == 0:
        return None
    k = idx[np.argmin(np.abs(v[idx] - np.median(v)))]
    return float(v[k] - i[k] * (v[k + 1] - v[k]) / (i[k + 1] - i[k]))


def _undegenerate(kappa_eff):
    """kappa with kappa^2 / (1 + kappa) = kappa_eff (the inverse of (6.3))."""
    return 0.5 * (kappa_eff + np.sqrt(kappa_eff**2 + 4.0 * kappa_eff))


def starting_pair(sweep, *, v_minus=None, degenerated=False, temperature_k=300.0):
    """A DiffPair and its reference voltage estimated from a sweep: tail from the swing,
    kappa from the slope at the zero crossing, offset from where the crossing sits."""
    v, i = sweep.inputs[:, 0], sweep.output_a
    v_cross = zero_crossing(v, i)
    v_minus = v_cross if v_minus is None else float(v_minus)
    i_bias = 0.5 * float(np.max(i) - np.min(i))
    order = np.argsort(v)
    slope = float(np.interp(v_cross, v[order], np.gradient(i[order], v[order])))
    kappa_eff = 2.0 * float(thermal_voltage(temperature_k)) * slope / i_bias
    kappa_eff = float(np.clip(kappa_eff, 0.05, 0.9))
    kappa = _undegenerate(kappa_eff) if degenerated else kappa_eff
    pair = DiffPair(
        i_bias=i_bias,
        kappa=float(np.clip(kappa, 0.05, 0.95)),
        v_offset=v_minus - v_cross,
        v_kappa_ref=v_minus,
        degenerated=degenerated,
        temperature_k=temperature_k,
        ic_max=1e6,
    )
    return pair, v_minus


def starting_shaper(kind, sweep=None):
    """The thesis shaper with each pair's kappa(V) referred to its own reference, and its
    tails scaled to the data's swing (``sweep`` given)."""
    shaper = (CosineShaper if kind == "cosine_shaper" else SineShaper).thesis(ic_max=1e6)
    shaper = eqx.tree_at(lambda s: s.pairs.v_kappa_ref, shaper, shaper.v_ref)
    if sweep is not None:
        model = np.asarray(shaper(sweep.inputs[:, 0]))
        scale = float(np.ptp(sweep.output_a) / np.ptp(model))
        if np.isfinite(scale) and scale > 0:
            shaper = eqx.tree_at(
                lambda s: (s.pairs.i_bias, s.i_sink),
                shaper,
                (shaper.pairs.i_bias * scale, shaper.i_sink * scale),
            )
    return shaper


def starting_gilbert(sweep=None, *, i_x=None, i_y=100e-9):
    """The thesis cell; I_x from the least-squares product dI_1 dI_2 / I_x when not given."""
    if i_x is None and sweep is not None:
        prod = sweep.inputs[:, 0] * sweep.inputs[:, 1]
        num = float(np.dot(prod, prod))
        den = float(np.dot(prod, sweep.output_a))
        i_x = num / den if den > 0 else None
    i_x = 100e-9 if i_x is None else i_x
    return GilbertMultiplier(i_x=i_x, i_y=i_y, ic_max=1e6)


def fit_data(
    sweep,
    *,
    v_ref=None,
    degenerated=False,
    i_x=None,
    steps=DEFAULT_STEPS,
    max_rms=DEFAULT_MAX_RMS,
    rtol=RTOL,
    atol=ATOL,
) -> FitReport:
    """Fit the behavioural block of ``sweep.kind`` to a sweep from anywhere (a CSV).

    The start is estimated from the data (:func:`starting_pair`, :func:`starting_shaper`,
    :func:`starting_gilbert`); ``v_ref`` is the pair's reference input in V (the data's
    zero crossing when omitted, so that ``v_offset`` is then relative to it), ``i_x`` the
    multiplier's input-1 common mode in A (estimated when omitted).
    """
    kind = sweep.kind
    v_minus = None
    if kind == "diff_pair":
        block, v_minus = starting_pair(sweep, v_minus=v_ref, degenerated=degenerated)
    elif kind in ("sine_shaper", "cosine_shaper"):
        block = starting_shaper(kind, sweep)
    elif kind == "gilbert":
        block = starting_gilbert(sweep, i_x=i_x)
    else:
        raise ValueError(f"unknown block kind {kind!r}")
    report = fit_sweep(
        block, sweep, v_minus=v_minus, steps=steps, max_rms=max_rms, rtol=rtol, atol=atol
    )
    if v_minus is not None:
        report = report._replace(params={**report.params, "v_ref_v": v_minus})
    return report
