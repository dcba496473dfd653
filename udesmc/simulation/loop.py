"""The one closed-loop core: observe -> control -> actuate -> step the plant.

Every simulated run of the project (the Sec. 5 plant, the rig on MuJoCo or on
the analytic model, batches of any size) goes through :func:`closed_loop`,
which knows a plant only through :class:`udesmc.plants.Plant` and a controller
only through :class:`udesmc.control.protocol.Controller`.

Per control sample k (t_k = k h):

1. read the plant's true state x_k;
2. measure it (``sensors.measure``; the state itself without sensors);
3. advance the reference model, if any: r_k and z_m,k;
4. u_k = controller.step(t_k, y_k), and copy ``controller.signals``;
5. apply u_{k - d} (``delay_samples`` d; 0 before the first command arrives)
   and advance the plant one control period with the disturbance at the
   instants it asks for.

The loop writes each sample into preallocated time-major block buffers and
moves whole blocks into the :class:`Trajectory`; it prints and logs nothing
(``progress`` and ``on_block`` are called once per block, never per sample).

Divergence policy (the same for every plant): after each block the recorded
states and commands are checked, and the first sample with a non-finite value,
a state component with |x| >= ``state_limit`` (default 1e6) or a command with
|u| >= ``command_limit`` (default 1e6, in the plant's input unit: V for the
rig, where no amplifier comes near it; None checks only for non-finite
commands) raises :class:`~udesmc.errors.SimulationDiverged` with that sample's
true time and state. At one sample the state comes first (it is read before
the command is computed). When the command went bad first, the message also
gives the time and state where the state then leaves its bound within the
block, or, if it does not, the plant's own warnings (MuJoCo refuses a control
beyond 1e10 and applies 0 instead). Numerical warnings of the plant (MuJoCo's)
also count; MuJoCo's automatic reset is switched off by the rig plant, so its
state shows the blow-up at the step where it happens.
"""

from __future__ import annotations

from collections.abc import Callable, Collection

import numpy as np

from udesmc import errors
from udesmc.simulation.kernel import CompiledBody
from udesmc.simulation.trajectory import LOOP_SERIES, Trajectory, first_bad_sample

__all__ = ["BLOCK", "COMMAND_LIMIT", "STATE_LIMIT", "closed_loop"]

#: |state| (in the plant's units) at or above this is divergence
STATE_LIMIT = 1e6
#: |command| (in the plant's input unit; V for the rig) at or above this is divergence
COMMAND_LIMIT = 1e6
#: control samples per block (disturbance precomputed, divergence checked, progress reported)
BLOCK = 1024


def closed_loop(
    plant,
    controller,
    t_final: float,
    *,
    sensors=None,
    disturbance=None,
    reference_model=None,
    x0=None,
    delay_samples: int = 0,
    record: Collection[str] | None = None,
    decimate: int = 1,
    state_limit: float = STATE_LIMIT,
    command_limit: float | None = COMMAND_LIMIT,
    progress: Callable[[float], None] | None = None,
    on_block: Callable[[Trajectory, int, int], None] | None = None,
) -> Trajectory:
    """Run the N closed loops of ``plant`` and ``controller`` from t = 0 to ``t_final``.

    Parameters
    ----------
    plant : udesmc.plants.Plant
    controller : udesmc.control.protocol.Controller
        Its ``sample_time`` is the control period; the batch must match the plant's.
    t_final : float
        Run length, s (> 0); samples at k h for k = 0 .. round(t_final / h).
    sensors : object with ``reset(x)`` and ``measure(x) -> y``, optional
        Measurement model (:class:`udesmc.sensors.Sensors`); None: y = x.
    disturbance : callable, optional
        d(t): times of shape (M,) give (N, M), in the plant's input unit
        (e.g. :class:`udesmc.signals.DisturbanceBank`); None: no disturbance.
    reference_model : udesmc.signals.ReferenceModel, optional
        Advanced once per sample; its r and z_m are recorded as
        ``extra["reference"]`` and ``extra["z_m"]``.
    x0 : array, optional
        Initial state (n,) or (N, n); default: the plant's rest.
    delay_samples : int
        Computation/transport delay d >= 0 in samples.
    record : collection of str, optional
        What to keep: any of ``LOOP_SERIES`` and controller signal names
        (default: everything). Unkept series are (N, 0) placeholders.
    decimate : int
        Keep every ``decimate``-th sample.
    state_limit, command_limit : float
        Divergence thresholds (see the module docstring; default 1e6 each);
        ``command_limit`` None checks the command only for non-finite values.
    progress : callable, optional
        Called with the fraction done after each block.
    on_block : callable, optional
        ``on_block(block, c0, c1)`` after each block (after its divergence check):
        ``block`` a Trajectory of the kept samples ``c0 .. c1 - 1`` alone, with every
        series whether ``record`` keeps it or not. Its arrays are views of the loop's
        buffers, overwritten by the next block: copy what you keep. With ``record=()``
        a run keeps nothing but what ``on_block`` keeps (metrics computed online).

    Returns
    -------
    Trajectory
    """
    h = float(errors.positive("sample_time", controller.sample_time))
    errors.positive("t_final", t_final)
    substeps = errors.integer_multiple("sample_time", h, plant.timestep, "the plant's physics timestep")
    N, n = plant.batch, plant.n
    if getattr(controller, "batch", N) != N or (sensors is not None and sensors.batch != N):
        raise errors.ConfigError(
            f"batch sizes differ: plant {N}, controller {getattr(controller, 'batch', N)}, "
            f"sensors {getattr(sensors, 'batch', N)}"
        )
    if not isinstance(delay_samples, (int, np.integer)) or delay_samples < 0:
        raise errors.ConfigError(f"delay_samples = {delay_samples!r} is not allowed; allowed: an integer >= 0")
    if not isinstance(decimate, (int, np.integer)) or decimate < 1:
        raise errors.ConfigError(f"decimate = {decimate!r} is not allowed; allowed: an integer >= 1")
    samples = int(round(t_final / h)) + 1
    kept = (samples - 1) // decimate + 1
    keep = None if record is None else set(record)
    wants = (lambda name: True) if keep is None else (lambda name: name in keep)

    offsets = np.asarray(plant.disturbance_offsets(substeps), dtype=float)
    Q = offsets.size
    plant.reset(x0)
    controller.reset()
    x_true = np.zeros((N, n))
    plant.state(x_true)
    if sensors is not None:
        sensors.reset(x_true)
    if reference_model is not None:
        reference_model.reset()

    block = min(BLOCK, samples)
    compiled = CompiledBody.of(plant, sensors, reference_model, controller, getattr(controller, "kernel_signals", None))
    compiled = compiled.claim() if compiled is not None else None
    xb = np.zeros((block, N, n))  # the state is always buffered: the divergence check needs it
    ub = np.zeros((block, N))
    sig_buf: dict[str, np.ndarray] | None = None
    nm = reference_model.n if reference_model is not None else 0
    rb = np.zeros((block, N)) if reference_model is not None or compiled else None
    zb = np.zeros((block, N, nm)) if reference_model is not None or compiled else None
    traj = Trajectory(
        t=np.arange(kept) * (h * decimate),
        x=np.zeros((N, kept if wants("x") else 0, n)),
        u=np.zeros((N, kept if wants("u") else 0)),
        disturbance=np.zeros((N, kept if wants("disturbance") else 0)),
    )
    if reference_model is not None:
        traj.extra["reference"] = np.zeros((N, kept if wants("reference") else 0))
        traj.extra["z_m"] = np.zeros((N, kept if wants("z_m") else 0, reference_model.n))
    pending = np.zeros((delay_samples + 1, N))  # ring buffer of the last d + 1 commands
    no_disturbance = np.zeros((N, Q))
    t_all = np.arange(samples) * h
    measure = sensors.measure if sensors is not None else None
    step = controller.step
    ref_step = reference_model.step if reference_model is not None else None

    def make_sig_buf(names_bool):
        unknown = set() if keep is None else keep - set(LOOP_SERIES) - {name for name, _ in names_bool}
        if unknown:
            raise errors.ConfigError(
                f"record = {sorted(unknown)!r} is not allowed; allowed: "
                f"{', '.join(LOOP_SERIES)} and the controller's signals "
                f"({', '.join(name for name, _ in names_bool) or 'none'})"
            )
        bufs = {
            name: np.zeros((block, N), dtype=bool if is_bool else float)
            for name, is_bool in names_bool
            if wants(name) or on_block is not None
        }
        for name, buf in bufs.items():
            if wants(name):
                traj.signals[name] = np.zeros((N, kept), dtype=buf.dtype)
        return bufs

    if compiled:
        sb = np.zeros((block, compiled.n_signals, N))
        sig_rows = {name: i for i, (name, _) in enumerate(controller.kernel_signals)}
        sig_buf = make_sig_buf(controller.kernel_signals)
        dq_zero = np.zeros((block, N, Q))

    with np.errstate(over="ignore", invalid="ignore"):  # divergence is reported, not warned about
        for k0 in range(0, samples, block):
            k1 = min(samples, k0 + block)
            tk = t_all[k0:k1]
            if disturbance is not None:
                dk = disturbance(tk)  # (N, B) at the samples
                if Q == 1 and offsets[0] == 0.0:
                    dq = np.ascontiguousarray(dk.T)[:, :, None]  # (B, N, 1)
                else:
                    dq = disturbance((tk[:, None] + offsets[None, :]).ravel()).reshape(N, k1 - k0, Q)
                    dq = np.ascontiguousarray(dq.transpose(1, 0, 2))  # (B, N, Q)
            else:
                dk, dq = None, None
            if compiled:
                compiled.run(k0, k1, samples, h, tk, xb, ub, zb, rb, sb, pending, dq if dq is not None else dq_zero)
                for name, buf in sig_buf.items():
                    buf[: k1 - k0] = sb[: k1 - k0, sig_rows[name]]
            else:
                for k in range(k0, k1):
                    j = k - k0
                    plant.state(x_true)
                    xb[j] = x_true
                    y = measure(x_true) if measure is not None else x_true
                    if ref_step is not None:
                        zb[j] = ref_step(k * h)
                        rb[j] = reference_model.r
                    u = step(k * h, y)
                    ub[j] = u
                    sigs = controller.signals
                    if sig_buf is None:
                        sig_buf = make_sig_buf([(name, np.asarray(v).dtype == bool) for name, v in sigs.items()])
                    for name, buf in sig_buf.items():
                        buf[j] = sigs[name]
                    if k + 1 == samples:
                        break
                    if delay_samples:
                        pending[k % (delay_samples + 1)] = u
                        u = pending[(k + 1) % (delay_samples + 1)]
                    plant.advance(u, dq[j] if dq is not None else no_disturbance)
            nb = k1 - k0
            _check_block(xb[:nb], ub[:nb], plant, k0, h, state_limit, command_limit)
            # move the block's kept samples (k % decimate == 0) into the trajectory
            first = (-k0) % decimate
            rows = slice(first, nb, decimate)
            cols = slice((k0 + first) // decimate, (k0 + first) // decimate + len(range(first, nb, decimate)))
            if traj.x.shape[1]:
                traj.x[:, cols] = xb[rows].transpose(1, 0, 2)
            if traj.u.shape[1]:
                traj.u[:, cols] = ub[rows].T
            if traj.disturbance.shape[1] and dk is not None:
                traj.disturbance[:, cols] = dk[:, rows]
            for name, buf in (sig_buf or {}).items():
                if name in traj.signals:
                    traj.signals[name][:, cols] = buf[rows].T
            if reference_model is not None:
                if traj.extra["reference"].shape[1]:
                    traj.extra["reference"][:, cols] = rb[rows].T
                if traj.extra["z_m"].shape[1]:
                    traj.extra["z_m"][:, cols] = zb[rows].transpose(1, 0, 2)
            if on_block is not None and cols.stop > cols.start:
                extra = {} if reference_model is None else {"reference": rb[rows].T, "z_m": zb[rows].transpose(1, 0, 2)}
                on_block(
                    Trajectory(
                        t=t_all[k0:k1][rows],
                        x=xb[rows].transpose(1, 0, 2),
                        u=ub[rows].T,
                        disturbance=dk[:, rows] if dk is not None else np.zeros((N, cols.stop - cols.start)),
                        signals={name: buf[rows].T for name, buf in (sig_buf or {}).items()},
                        extra=extra,
                    ),
                    cols.start,
                    cols.stop,
                )
            if progress is not None:
                progress(k1 / samples)
    return traj


def _check_block(xb, ub, plant, k0: int, h: float, state_limit: float, command_limit: float | None) -> None:
    """Raise SimulationDiverged at the first bad sample of the block (state or command)."""
    warnings = plant.warnings()
    c_limit = np.inf if command_limit is None else command_limit
    if (
        not warnings
        and np.isfinite(ub).all()
        and np.abs(ub).max() < c_limit
        and np.isfinite(xb).all()
        and np.abs(xb).max() < state_limit
    ):
        return
    names = "[" + ", ".join(getattr(plant, "state_names", ())) + "]"
    unit = getattr(plant, "input_unit", "")
    unit = f" {unit}" if unit else ""
    plant_text = getattr(plant, "warning_text", lambda: "")()
    state_hit = first_bad_sample(xb.transpose(1, 0, 2), state_limit)  # (run, k)
    command_hit = first_bad_sample(ub.T, c_limit)
    if state_hit is None and command_hit is None:  # only warnings: MuJoCo flagged a step without a bad sample
        raise errors.SimulationDiverged(
            (k0 + len(xb) - 1) * h,
            xb[-1, 0],
            where=f"state {names} of plant 0 at the end of the block",
            detail=plant_text or f"{warnings} plant warnings",
        )
    if command_hit is None or (state_hit is not None and state_hit[1] <= command_hit[1]):
        run, k = state_hit
        raise errors.SimulationDiverged((k0 + k) * h, xb[k, run], where=f"state {names} of plant {run}")
    run, k = command_hit
    allowed = f"|u| < {command_limit:g}{unit}" if command_limit is not None else "a finite command"
    later = first_bad_sample(xb[k + 1 :, run : run + 1].transpose(1, 0, 2), state_limit)
    if later is not None:
        k_x = k + 1 + later[1]
        detail = (
            f"the state leaves its bound |x| < {state_limit:g} at t = {(k0 + k_x) * h:.6g} s: "
            f"{errors.fmt_value(xb[k_x, run])}"
        )
    elif warnings:
        detail = f"the plant did not apply it ({plant_text or f'{warnings} plant warnings'})"
    else:
        detail = None
    raise errors.SimulationDiverged(
        (k0 + k) * h,
        xb[k, run],
        where=f"command of plant {run}",
        value=ub[k, run],
        body=f"command u = {float(ub[k, run]):.4g}{unit} of plant {run}, beyond "
        f"{allowed}, at state {names} = {errors.fmt_value(xb[k, run])}",
        detail=detail,
    )
