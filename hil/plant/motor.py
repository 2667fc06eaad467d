"""The motor and its load as one object: :class:`PmsmPlant` (state, buffers, advance).

The kernels it runs live below it: the dq model's RK4 and its helpers in
:mod:`hil.plant.pmsm`, the interval solution in :mod:`hil.plant.interval` (which uses
those helpers), so neither kernel module imports this one.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from firmware_model.jit import float_buffer, grown, int_buffer
from hil.plant import layout as lay
from hil.plant.interval import advance
from hil.plant.params import Integrator
from hil.plant.pmsm import PlantState, SampleLog, load_at, record_sample, table_columns

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from firmware_model.jit import FloatBuffer, IntBuffer
    from hil.plant.params import LoadProfile, PmsmParams


class PmsmPlant:
    """The motor and its mechanical load, advanced under constant alpha-beta voltages.

    Its state lives in the flat buffers of :mod:`hil.plant.layout`;
    :func:`hil.plant.interval.advance` (a kernel, compiled when numba is available)
    advances it.

    Parameters
    ----------
    motor : PmsmParams
        Machine parameters.
    load : LoadProfile
        Load torque as a function of time.
    sample_dt : float
        Grid (s) on which true states are recorded into :attr:`samples`.
    h_max : float
        Largest RK4 sub-step (s); also the longest stretch between two trip checks.
    integrator : Integrator
        The interval solution where it applies (default) or RK4 everywhere.

    Examples
    --------
    >>> from hil.plant.params import LoadProfile, PmsmParams
    >>> m = PmsmParams(r_s=0.12, l_d=3.3e-4, l_q=3.3e-4, psi_p=0.07 / 7.5, p=5, j_rotor=5.88e-4)
    >>> plant = PmsmPlant(m, LoadProfile())
    >>> plant.advance(1.0, 0.0, 1e-3)
    >>> plant.state.i_d > 0
    True
    """

    def __init__(
        self,
        motor: PmsmParams,
        load: LoadProfile,
        *,
        sample_dt: float = 5e-6,
        h_max: float = 5e-6,
        integrator: Integrator = Integrator.CLOSED_FORM,
    ) -> None:
        if not sample_dt > 0.0 or not h_max > 0.0:
            raise ValueError("sample_dt and h_max must be > 0")
        self.motor = motor
        self.load = load
        self.sample_dt = sample_dt
        self.h_max = h_max
        m = motor
        breakpoints = load.breakpoints()
        values = [0.0] * (lay.LOAD + 3 * len(breakpoints))
        values[lay.R_S:lay.B_VISC + 1] = (m.r_s, m.l_d, m.l_q, m.psi_p, float(m.p), m.j_rotor,
                                      m.b_visc)
        values[lay.H_MAX] = h_max
        values[lay.SAMPLE_DT] = sample_dt
        values[lay.T_LOAD0] = load.t_load_initial
        values[lay.I_TRIP] = math.inf
        values[lay.OMEGA_TRIP] = math.inf
        values[lay.TRIP_T] = math.nan
        values[lay.DC_C] = values[lay.DC_RS] = 1.0  # no DC-link model: unused
        values[lay.DC_UTRIP] = values[lay.DC_UCH] = values[lay.DC_RCH] = math.inf
        values[lay.FI_GAIN] = values[lay.FI_GAIN + 1] = 1.0
        values[lay.FI_STUCK] = values[lay.FI_STUCK + 1] = math.nan
        values[lay.ANGLE] = math.nan  # no angle cached
        for i, (time_s, torque, slope) in enumerate(breakpoints):
            values[lay.LOAD + 3 * i: lay.LOAD + 3 * i + 3] = (time_s, torque, slope)
        self.f: FloatBuffer = float_buffer(values)
        """Float state (:mod:`hil.plant.layout`); may be replaced by a larger buffer."""
        ints = [0] * lay.INT_SIZE
        ints[lay.N_LOADS] = len(breakpoints)
        ints[lay.LOAD_RAMPS] = 1 if any(slope != 0.0 for _, _, slope in breakpoints) else 0
        ints[lay.TOPO] = 3  # three phases conduct (hil.plant.stage.TOPO_THREE)
        ints[lay.TRIP_K] = -1
        ints[lay.INTEGRATOR] = 1 if integrator is Integrator.CLOSED_FORM else 0
        ints[lay.NOISE_OFF] = ints[lay.NOISE_POS] = ints[lay.NOISE_END] = len(values)
        self.n: IntBuffer = int_buffer(ints)
        """Int state (:mod:`hil.plant.layout`)."""
        self.sample_table: FloatBuffer = float_buffer(0)
        """Flat sample table, ``SAMPLE_WIDTH`` floats per sample."""
        self.reset()

    def reset(self, i_d: float = 0.0, i_q: float = 0.0, omega: float = 0.0,
              theta: float = 0.0) -> None:
        """Restart at t = 0 from the given state and clear the samples."""
        f = self.f
        f[lay.T] = 0.0
        f[lay.I_D] = i_d
        f[lay.I_Q] = i_q
        f[lay.OMEGA] = omega
        f[lay.THETA] = theta
        self.n[lay.SAMPLES] = 0
        self.n[lay.SAMPLE_BASE] = 0
        self.n[lay.N_CLOSED] = 0
        self.n[lay.N_INTEG] = 0
        # a fresh table: sample logs handed out before stay valid
        self.sample_table = float_buffer(1024 * lay.SAMPLE_WIDTH)
        record_sample(self.f, self.n, self.sample_table)

    def reserve_samples(self, count: int) -> None:
        """Make room for ``count`` more samples."""
        need = (int(self.n[lay.SAMPLES]) - int(self.n[lay.SAMPLE_BASE]) + count) * \
            lay.SAMPLE_WIDTH
        if len(self.sample_table) < need:
            self.sample_table = grown(self.sample_table, max(need, 2 * len(self.sample_table)))

    @property
    def t(self) -> float:
        """Current simulated time (s)."""
        return float(self.f[lay.T])

    @property
    def _t(self) -> float:
        return float(self.f[lay.T])

    @property
    def _i_d(self) -> float:
        return float(self.f[lay.I_D])

    @property
    def _i_q(self) -> float:
        return float(self.f[lay.I_Q])

    @property
    def _omega(self) -> float:
        return float(self.f[lay.OMEGA])

    @property
    def _theta(self) -> float:
        return float(self.f[lay.THETA])

    @property
    def state(self) -> PlantState:
        """The current true state."""
        f = self.f
        t = float(f[lay.T])
        return PlantState(t, float(f[lay.I_D]), float(f[lay.I_Q]), float(f[lay.OMEGA]),
                          float(f[lay.THETA]), float(load_at(f, self.n, t)))

    @property
    def samples(self) -> SampleLog:
        """The samples not yet drained: read-only array columns (a snapshot of the table)."""
        table = table_columns(self.sample_table, self.pending_samples, lay.SAMPLE_WIDTH)
        log = SampleLog()
        for i, name in enumerate(lay.SAMPLE_FIELDS):
            setattr(log, name, table[:, i])
        return log

    @property
    def pending_samples(self) -> int:
        """Samples in the table (recorded and not yet drained)."""
        return int(self.n[lay.SAMPLES]) - int(self.n[lay.SAMPLE_BASE])

    def drain_samples(self) -> NDArray[np.float64]:
        """The pending samples as a ``(n, SAMPLE_WIDTH)`` copy; the table starts over.

        Sampling instants are unaffected (they follow the total count), so a run
        drained in chunks records exactly the samples of one that is not.
        """
        count = self.pending_samples
        table = np.array(table_columns(self.sample_table, count, lay.SAMPLE_WIDTH))
        self.n[lay.SAMPLE_BASE] = int(self.n[lay.SAMPLES])
        return table

    def advance(self, u_alpha: float, u_beta: float, t_end: float) -> None:
        """Integrate from the current time to ``t_end`` (s) under constant u_alpha, u_beta (V)."""
        span = max(0.0, t_end - float(self.f[lay.T]))
        self.reserve_samples(int(span / self.sample_dt) + 2)
        advance(self.f, self.n, self.sample_table, float(u_alpha), float(u_beta), float(t_end))

    @property
    def intervals(self) -> dict[str, int]:
        """Intervals advanced since :meth:`reset`: ``{"closed_form": n, "integrator": n}``."""
        return {"closed_form": int(self.n[lay.N_CLOSED]), "integrator": int(self.n[lay.N_INTEG])}
