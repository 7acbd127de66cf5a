"""Residual generation: innovation-form observers and banks of structured residuals.

An identified model in innovation form (:class:`mexfdi.ident.StateSpaceModel`)

.. math::

    x(t+1) = A x(t) + B u(t) + H e(t), \\qquad y(t) = C x(t) + D u(t) + e(t)

gives the diagnostic observer of the lecture's "Observer-based Approach for FDI" slide

.. math::

    \\hat x(t+1) = A \\hat x(t) + B u(t) + H \\varepsilon(t), \\qquad
    \\varepsilon(t) = y(t) - C \\hat x(t) - D u(t), \\qquad r(t) = W \\varepsilon(t),

whose estimation error obeys ``e_x(t+1) = (A - HC) e_x(t)`` ("Residual Generation (i)"), so the
residual of a fault-free record tends to ``W e(t)``: zero-mean and white when the model is right.

Conventions
-----------
- Models are identified on mean-removed data; an observer keeps the offsets ``u_mean`` and
  ``y_mean`` (telemetry units) and subtracts them from the telemetry columns it is driven by.
- ``W`` is the identity or the whitening matrix of the fault-free residual covariance.
- Arrays are ``(runs, samples, signals)``.

Modules, one concept each
-------------------------
:mod:`~mexfdi.residuals.observer`
    The types: ``Observer`` (one innovation-form residual generator driven by named
    telemetry columns), ``ResidualBank`` (observers, one structured residual each) and
    ``ResidualError``.
:mod:`~mexfdi.residuals.generation`
    The residuals of a bank over a batch of runs (``residuals``, ``residual_norms``,
    ``observer_states``): the compiled loop (numba) beside its reference, ``observer_system``;
    fault-free residuals with the observers' states saved (``residual_checkpoints``) and a
    fault case's resumed from them at its onset (``resumed_residuals``).
:mod:`~mexfdi.residuals.whitening`
    The weighting ``W``: ``whitening`` of fault-free residuals, ``whiten_bank``.
:mod:`~mexfdi.residuals.structured`
    Banks identified per subset of columns (dedicated and generalised output and input
    schemes, ``identify_bank``) and the hardware-redundancy observer of two co-aligned sensors.
:mod:`~mexfdi.residuals.bankfile`
    Bank files (``.npz``): ``save_bank``, ``load_bank``, ``ResidualFileError``.
"""
