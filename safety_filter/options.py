"""The values the safety filter's options take, importable without its solvers.

Plain constants (and a solver lookup that imports nothing): the ``stepstone`` command
line builds its parser from them; the modules that implement the options import them
from here.
"""

from __future__ import annotations

from importlib.util import find_spec

#: The paper's two controllers: with the uncertainty bounds' worst case, or without.
CONTROLLERS = ("robust", "nominal")
#: How a robust QP bounds the model error (:mod:`safety_filter.rabbit.rows`): "certified"
#: (exact, per state, from the declared payload set) or "calibrated" (sampled boxes).
BOUNDS = ("certified", "calibrated")
#: The filter's policy authority (:class:`~safety_filter.filter.wrapper.FilterConfig`).
AUTHORITIES = ("tube", "predictive")
#: The backup's gaits (``FilterConfig.gaits``): the shipped library or the gait family.
BACKUP_GAITS = ("library", "family")
#: Predictive authority's acceptance rules of a verified block.
ACCEPT_RULES = ("ratchet", "lands", "margin")
#: The QP backends of :data:`safety_filter.core.qp.BACKENDS`, in registry order, each with the
#: module its solver needs (quadprog is an optional dependency).
QP_BACKENDS = {"daqp": "daqp", "osqp": "osqp", "quadprog": "quadprog", "activeset": "numba"}
#: The compiled Goldfarb-Idnani solver of :mod:`safety_filter.core.dense_qp` (exact, verified
#: against DAQP on random and recorded QPs, about 2.5x faster per call). DAQP's warm start
#: returned points up to 6e-6 infeasible on the controller's QPs, which sent ticks to the
#: relaxed QP needlessly.
DEFAULT_BACKEND = "activeset"


def installed_backends() -> tuple[str, ...]:
    """Names of the shipped backends whose solver library is installed (none imported).

    Returns:
        Backend names, in registry order (:func:`safety_filter.core.qp.available_backends`
        adds the backends registered at run time).
    """
    return tuple(name for name, module in QP_BACKENDS.items() if find_spec(module) is not None)
