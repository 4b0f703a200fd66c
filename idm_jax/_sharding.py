r"""Batched simulation and fits, sharded over every device JAX sees.

The batch axis is split across a 1-D :class:`jax.sharding.Mesh` (axis name
``"batch"``) with :func:`jax.shard_map`: each device runs its own slice of the batch
as a vmapped solve, with its own step loop (no cross-device synchronisation per step;
a device stops when its slowest lane is done). The batch is padded to a multiple of
the number of devices by repeating its last element, and the padding is dropped again.

On one CPU this is plain ``jit(vmap(...))``. To see several devices:

- several CPU "devices" in one process (tests, or to use several cores for large
  batches): ``XLA_FLAGS=--xla_force_host_platform_device_count=4`` before importing jax;
- GPUs: ``pip install -U "jax[cuda12]"``; every visible GPU is a device;
- several hosts: start the same program on every host and call
  :func:`initialize_distributed` (a thin wrapper of :func:`jax.distributed.initialize`)
  before anything else touches JAX; :func:`batch_mesh` then spans the devices of all
  hosts (``jax.devices()`` is global), each host feeding and reading its own shards
  (:func:`fetch` collects a whole result on every host). See docs/performance.md for
  the launch commands.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

BATCH_AXIS = "batch"


def initialize_distributed(**kwargs) -> None:
    """Join a multi-host JAX job: ``jax.distributed.initialize(**kwargs)``.

    With no arguments JAX reads the cluster from the environment (SLURM, Open MPI,
    Kubernetes/TPU) or from ``JAX_COORDINATOR_ADDRESS``, ``JAX_NUM_PROCESSES`` and
    ``JAX_PROCESS_ID``; pass ``coordinator_address="host0:1234", num_processes=N,
    process_id=i`` to set them explicitly. Call it once per process, first.
    """
    import os

    env = {
        "coordinator_address": "JAX_COORDINATOR_ADDRESS",
        "num_processes": "JAX_NUM_PROCESSES",
        "process_id": "JAX_PROCESS_ID",
    }
    for key, var in env.items():
        if key not in kwargs and var in os.environ:
            val = os.environ[var]
            kwargs[key] = int(val) if key != "coordinator_address" else val
    jax.distributed.initialize(**kwargs)


def fetch(tree):
    """NumPy copies of the array leaves of `tree`, whole, on every process.

    In one process this is ``np.asarray``. In a multi-host job a sharded result spans
    other hosts' devices and cannot be read directly; its shards are collected with
    :func:`jax.experimental.multihost_utils.process_allgather`, a collective: every
    process must call :func:`fetch` on the same result.
    """

    def get(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            from jax.experimental import multihost_utils

            return np.asarray(multihost_utils.process_allgather(x, tiled=True))
        return np.asarray(x)

    return jax.tree.map(lambda x: get(x) if eqx.is_array(x) else x, tree)


def batch_mesh(devices: Sequence[jax.Device] | None = None) -> Mesh:
    """A 1-D mesh with axis ``"batch"`` over `devices` (default: all of ``jax.devices()``)."""
    devs = np.asarray(jax.devices() if devices is None else list(devices))
    return Mesh(devs, (BATCH_AXIS,))


def batch_size(tree) -> int:
    sizes = {
        int(np.shape(x)[0])
        for x in jax.tree.leaves(tree)
        if eqx.is_array_like(x) and np.ndim(x) > 0
    }
    if len(sizes) != 1:
        raise ValueError(
            f"every batched array needs the same leading (batch) size, got sizes {sorted(sizes)}"
        )
    return sizes.pop()


def _pad(tree, n_to: int):
    def pad(x):
        x = jnp.asarray(x)
        k = n_to - x.shape[0]
        if k == 0:
            return x
        return jnp.concatenate([x, jnp.repeat(x[-1:], k, axis=0)])

    return jax.tree.map(pad, tree)


def shard_batch(tree, mesh: Mesh):
    """Place the leaves of `tree` (leading axis = batch) on `mesh`, split over the batch."""
    sharding = NamedSharding(mesh, P(BATCH_AXIS))
    return jax.device_put(tree, sharding)


def sharded_vmap(
    fn: Callable,
    batched: tuple,
    broadcast: tuple = (),
    static: tuple = (),
    *,
    mesh: Mesh | None = None,
    manual: bool = True,
):
    """``vmap(fn)(*batched, *broadcast, *static)`` with the batch split over `mesh`.

    `batched` is a tuple of pytrees whose array leaves share a leading batch axis;
    `broadcast` a tuple of pytrees shared by every lane (arrays are replicated, other
    leaves are static); `static` hashable values passed as they are (solver configs,
    counts). ``fn(*lane_args, *broadcast, *static)`` is called per lane. The result
    has the input's batch size. Compiled once per `fn`, mesh, shapes and static values
    (pass the same `fn` object to reuse the compilation). This is the helper behind
    :func:`simulate_batch` and :func:`idm_jax.fit_batch`.

    `manual` picks how the batch is split when the mesh has several devices:

    - ``True`` (simulations): :func:`jax.shard_map`; each device runs its own slice as
      a vmapped program with its own loops (no cross-device synchronisation per step).
    - ``False`` (fits): ``jit`` of the whole vmapped batch with the batch axis sharded
      over the mesh (XLA's SPMD partitioner splits it; a loop's stopping test becomes
      an all-reduce, so the devices iterate in lockstep). Needed where the lane
      function uses lineax (optimistix' Levenberg-Marquardt): lineax's linear solves
      fail to trace inside ``shard_map``/``pmap`` with jax 0.10 ("pytree does not match
      out_structure", lineax issue #185: an operator's structure carries the manual
      mesh's sharding, the vector's does not).
    """
    mesh = batch_mesh() if mesh is None else mesh
    static_args = static
    arrays, static = eqx.partition(tuple(batched), eqx.is_array)
    n = batch_size(arrays)
    n_dev = int(mesh.devices.size)
    n_pad = -(-n // n_dev) * n_dev
    arrays = _pad(arrays, n_pad)
    if n_dev > 1:
        arrays = shard_batch(arrays, mesh)
    b_arrays, b_static = eqx.partition(tuple(broadcast), eqx.is_array)
    out = _run_sharded(
        fn,
        mesh if n_dev > 1 else None,
        arrays,
        static,
        b_arrays,
        b_static,
        _Static(tuple(static_args)),
        bool(manual),
    )
    return jax.tree.map(lambda x: x[:n], out)


class _Static:
    """A hashable box: its content is a static (compile-time) argument of the jit."""

    def __init__(self, value):
        self.value = value

    def __hash__(self):
        return hash(self.value)

    def __eq__(self, other):
        return isinstance(other, _Static) and self.value == other.value


@eqx.filter_jit
def _run_sharded(fn, mesh, arrays, static, b_arrays, b_static, st, manual=True):
    def local(arr, barr):
        bcast = eqx.combine(barr, b_static)
        return jax.vmap(lambda *lane: fn(*lane, *bcast, *st.value))(*eqx.combine(arr, static))

    if mesh is None:
        return local(arrays, b_arrays)
    if not manual:
        split = NamedSharding(mesh, P(BATCH_AXIS))
        arrays = jax.lax.with_sharding_constraint(arrays, split)
        out = local(arrays, b_arrays)
        return jax.lax.with_sharding_constraint(out, split)
    return jax.shard_map(
        local, mesh=mesh, in_specs=(P(BATCH_AXIS), P()), out_specs=P(BATCH_AXIS), check_vma=False
    )(arrays, b_arrays)


def stack(trees):
    """Stack a list of equally-structured pytrees (params, waveforms) into a batch."""
    return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)


def simulate_batch(
    params,
    waveforms,
    cycles: int,
    *,
    ts=None,
    config=None,
    final_only: bool | None = None,
    mesh: Mesh | None = None,
    check=True,
):
    """Simulate a batch of parameter sets and/or waveforms, sharded over all devices.

    **Arguments:**

    - `params`: an :class:`IDMParams` (or :class:`IDM`) whose leaves have a leading
      batch axis (build one with :func:`stack`), or a list of them; or a single
      unbatched one to share across the batch of waveforms.
    - `waveforms`: a batched waveform (same structure, leading batch axis), a list, or
      one waveform for every parameter set.
    - `cycles`: static number of periods; `ts`: physical save times shared by the
      batch (default: only the initial and final state, the cheapest).
    - `config`: :class:`SolverConfig` (default ``DEFAULT_SOLVER``); `mesh`: default
      :func:`batch_mesh` over all devices.

    **Returns:** a batched :class:`Trajectory` (leading axis = batch). With `check`,
    a failed lane raises :class:`SimulationError` naming the lane; otherwise inspect
    ``traj.result``.
    """
    from ._fold import with_folds
    from ._model import IDM
    from ._params import IDMParams
    from ._simulate import DEFAULT_SOLVER, SimulationError, _as_model, step_budget

    config = DEFAULT_SOLVER if config is None else config
    if isinstance(params, (list, tuple)):
        params = stack([_as_model(p, IDM) for p in params])
    elif params is None or isinstance(params, IDMParams):
        params = _as_model(params, IDM)
    if isinstance(waveforms, (list, tuple)):
        waveforms = stack(list(waveforms))
    pb = _is_batched(params)
    wb = _is_batched(waveforms)
    if not (pb or wb):
        raise ValueError(
            "simulate_batch: give a batch of params or of waveforms "
            "(leaves with a leading batch axis, or a list)"
        )
    n = batch_size(tuple(x for x, b in ((params, pb), (waveforms, wb)) if b))
    if final_only is None:
        final_only = ts is None
    # exact exponents every lane shares (the drive's p, the friction's n): compiled in
    config = with_folds(config, params, waveforms)
    # one static step budget for the whole batch: the longest lane's
    w_rep = _longest(waveforms) if wb else waveforms
    max_steps = step_budget(w_rep, int(cycles), config)
    ts_arr = None if ts is None else jnp.asarray(ts, dtype=float)
    statics = (int(cycles), config, int(max_steps), bool(final_only))
    if pb and wb:
        traj = sharded_vmap(_lane, (params, waveforms), (ts_arr,), statics, mesh=mesh)
    elif pb:
        traj = sharded_vmap(_lane, (params,), (waveforms, ts_arr), statics, mesh=mesh)
    else:
        traj = sharded_vmap(_lane_w, (waveforms,), (params, ts_arr), statics, mesh=mesh)
    if check:
        res = fetch(traj.result._value)
        bad = np.flatnonzero(res != 0)
        if bad.size:
            raise SimulationError(
                f"{bad.size} of {n} simulations failed (first: lane {bad[0]}, steps "
                f"{int(fetch(traj.num_steps)[bad[0]])}): raise max_steps_per_ms in "
                f"SolverConfig or check those parameters; pass check=False to keep the rest"
            )
    return traj


def _lane(m, w, ts, cycles, config, max_steps, final_only):
    from ._simulate import _trajectory, resolve_adjoint

    return _trajectory(m, w, cycles, ts, resolve_adjoint(config), max_steps, final_only)


def _lane_w(w, m, *rest):
    return _lane(m, w, *rest)


def _is_batched(tree) -> bool:
    from .waveforms import Sampled

    if isinstance(tree, Sampled):
        return np.ndim(tree.t) == 2
    leaves = [x for x in jax.tree.leaves(tree) if eqx.is_array(x)]
    return bool(leaves) and any(np.ndim(x) >= 1 for x in leaves)


def _longest(waveforms):
    """The batch member with the longest period (sets the static step budget)."""
    T = getattr(waveforms, "T", None)
    if T is None:
        return jax.tree.map(lambda x: x[0] if eqx.is_array(x) else x, waveforms)
    i = int(np.argmax(np.asarray(T)))
    return jax.tree.map(lambda x: x[i] if eqx.is_array(x) else x, waveforms)


__all__ = [
    "BATCH_AXIS",
    "batch_mesh",
    "fetch",
    "initialize_distributed",
    "shard_batch",
    "sharded_vmap",
    "simulate_batch",
    "stack",
]
