"""FMCW IF-signal synthesis from point scatterers, for every chirp, TX slot, RX and sample.

Signal model (docs/simulator.md, Physics model; complex1x after correct I/Q decoding).
For scatterer ``s`` at range ``R_qs`` (radar array reference point to scatterer, m) at the
centre of chirp ``q``'s ADC window and radial velocity ``v_s`` (m/s, > 0 receding):

    x[q, v, n] = a_s * exp(j 4 pi f_c R_qs / c)                          carrier / doppler
                     * exp(-j pi (f_c / f_d) (col_v u_col + row_v u_row)) virtual array
                     * exp(j 2 pi f_b,qs (n - N/2) / f_s)                 beat (fast time)

with ``f_b = 2 (S (R + bias) + f_c v) / c`` (positive beat frequency; the ``f_c v`` term is
the intra-chirp doppler), ``f_c`` the carrier at the centre of the ADC window, ``f_d`` the
antenna design frequency (element pitch lambda_d / 2), ``(col_v, row_v)`` the board's
``virtual_positions()`` and ``u`` the unit vector to the scatterer in the radar frame. ``R_qs``
is evaluated at every chirp's own time, TDM slot offset included (chirp q = loop * N_tx +
slot starts at ``q * T_c``), so doppler, the TDM motion phase and range migration all come out
of the geometry. Approaching scatterers give negative doppler bins; the element closer to
the scatterer has the smaller phase (docs/dsp.md, Inputs and conventions).

Amplitude ``a_s = K * 10^(-backoff/20) * 10^((rxGain - 30)/20) * G(u) sqrt(sigma_s) / R^2 *
H_hpf(f_b) * H_lpf(f_b)``: ``G`` the two-way element pattern (cos^q per array axis), ``K`` the
system constant in ADC counts (``SYSTEM_COUNTS``), first-order IF high-pass filters at the
cfg's HPF1/HPF2 corners and an anti-alias low-pass at the usable IF bandwidth.

Vectorised: the per-(chirp, scatterer) carrier and per-(channel, scatterer) angle factors
are multiplied into a coefficient tensor that one matrix product per block of chirps maps
onto the fast-time exponentials. Within a block the beat frequency is expanded to first
order around the block centre; blocks are sized so that the neglected second-order phase
stays below ``FAST_TIME_PHASE_TOL`` rad.

Frames: the radar frame has axes (col, row, boresight) = the directions of increasing
virtual-array column and row and the antenna boresight (right-handed). A pose gives the
radar position in the world (m) and the rotation whose columns are those axes in the world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from onboard_agent.radar.chirp import C, RadarConfig

SYSTEM_COUNTS = 1000.0
"""ADC counts (16-bit scale) of a 1 m^2 scatterer at 1 m on boresight, 0 dB backoff, 30 dB
RX gain: sets the absolute level the DSP's fixed log-power window [10, 25] sees."""
FAST_TIME_PHASE_TOL = 0.2
"""Max fast-time phase excursion (rad) of the first-order beat expansion inside a block."""
HPF1_KHZ = (175.0, 235.0, 350.0, 700.0)
HPF2_KHZ = (350.0, 700.0, 1400.0, 2800.0)


@dataclass(frozen=True)
class AntennaModel:
    """Element pattern and design frequency of a board (modelling choices, see docs).

    One-way power pattern ``cos(theta_col)^q_col * cos(theta_row)^q_row`` where
    ``theta_col = atan2(u_col, u_bore)`` (likewise for rows); nothing behind the board.
    ``design_freq_ghz``: the frequency at which the element pitch is lambda / 2.
    """

    q_col: float
    q_row: float
    design_freq_ghz: float


ANTENNAS: dict[str, AntennaModel] = {
    # ODS: wide (about 120 deg) beam on both axes.
    "xwr6843isk-ods": AntennaModel(q_col=1.2, q_row=1.2, design_freq_ghz=62.0),
    # 1843BOOST: wide azimuth, narrow elevation (about +-20 deg at -6 dB two-way).
    "iwr1843boost": AntennaModel(q_col=1.5, q_row=8.0, design_freq_ghz=77.0),
}


class Trajectory(Protocol):
    """Radar motion: position (T,3) m, rotation (T,3,3) radar->world, velocity (T,3) m/s."""

    def position(self, t: np.ndarray) -> np.ndarray: ...

    def rotation(self, t: np.ndarray) -> np.ndarray: ...

    def velocity(self, t: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class Pose:
    """Radar pose at one instant: world position (3,) m, rotation (3,3) radar->world, velocity
    (3,) m/s (world)."""

    t: float
    position: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray

    @staticmethod
    def of(traj: Trajectory, t: float) -> Pose:
        tt = np.array([t])
        return Pose(t, traj.position(tt)[0], traj.rotation(tt)[0], traj.velocity(tt)[0])

    def to_radar(self, world: np.ndarray) -> np.ndarray:
        """World points (S,3) -> radar-frame coordinates (S,3)."""
        return (world - self.position) @ self.rotation


@dataclass(frozen=True)
class Scatterers:
    """Point scatterers. ``pos`` (S,3) m at time ``t_ref`` s, ``vel`` (S,3) m/s, ``amp`` (S,)
    complex: sqrt(RCS / m^2) with the scatterer's phase. ``body``: positions are in the radar
    frame and fixed to it (leakage, airframe), otherwise in the world frame."""

    pos: np.ndarray
    vel: np.ndarray
    amp: np.ndarray
    t_ref: float = 0.0
    body: bool = False

    def __len__(self) -> int:
        return int(self.amp.shape[0])

    @staticmethod
    def empty(body: bool = False) -> Scatterers:
        z = np.zeros((0, 3))
        return Scatterers(z, z, np.zeros(0, complex), 0.0, body)


@dataclass(frozen=True)
class FrameTerms:
    """Per-scatterer terms of one frame: ``amp`` (S,) complex counts (pattern, range, IF
    filters included), ``carrier_rad`` (Q,S) 4 pi f_c R / c mod 2 pi, ``beat_hz`` (Q,S),
    ``steer_rad`` (V,S) array phase, ``radial_m_s`` (S,)."""

    amp: np.ndarray
    carrier_rad: np.ndarray
    beat_hz: np.ndarray
    steer_rad: np.ndarray
    radial_m_s: np.ndarray


@dataclass(frozen=True)
class Impairments:
    """Hardware non-idealities of one radar unit (ADC counts at the 16-bit scale).

    ``noise_counts``: thermal noise std per I and per Q sample. ``channel_error`` (V,) complex:
    residual gain/phase error of each virtual channel after the cfg's compensation (the
    board's true channel response is ``channel_error / comp`` in ADC terms; the cube
    assembler's inverse applies the ``1 / comp``). ``range_bias_m``: the delay offset the cfg's
    compRangeBiasAndRxChanPhase range bias corrects (apparent range = true + bias).
    ``gain_db``: overall gain deviation of this unit.

    Receiver-chain errors (applied by :class:`~onboard_agent.sim.radar.adc.AdcStage` to the
    raw ADC values, per physical RX): ``iq_gain_db`` / ``iq_phase_deg`` (num_rx,) the Q
    branch's gain and quadrature error against I (an image at the negative beat frequency);
    ``dc_offset`` (num_rx,) complex counts added to every sample; ``phase_noise_deg`` the rms
    LO phase error of each chirp, common to all channels. Antenna errors (applied by
    :class:`FmcwSynth`): ``position_error`` (V, 2) row/col offsets of each virtual element in
    lambda/2 units (a direction-dependent phase error), ``pattern_scale`` (col, row) factors on
    the element pattern's exponents (a wider or narrower beam). The defaults are an ideal
    receiver.
    """

    noise_counts: float = 8.0
    channel_error: np.ndarray | None = None
    range_bias_m: float = 0.0
    gain_db: float = 0.0
    iq_gain_db: np.ndarray | None = None
    iq_phase_deg: np.ndarray | None = None
    dc_offset: np.ndarray | None = None
    phase_noise_deg: float = 0.0
    position_error: np.ndarray | None = None
    pattern_scale: tuple[float, float] = (1.0, 1.0)


def chirp_times(radar: RadarConfig) -> np.ndarray:
    """Centre of each chirp's ADC window from the frame start, s, shape (loops * N_tx,)."""
    q = np.arange(radar.loops_per_frame * radar.num_tx)
    fs = radar.sample_rate_ksps * 1e3
    return (
        q * radar.chirp_period_us * 1e-6
        + (radar.idle_us + radar.adc_start_us) * 1e-6
        + radar.samples / (2.0 * fs)
    )


def frame_start_s(radar: RadarConfig, index: int) -> float:
    """Start of frame ``index`` (its first chirp's idle time), s from frame 0."""
    return index * radar.frame_period_ms * 1e-3


def _first_order_hpf(f: np.ndarray, corner: float) -> np.ndarray:
    jf = 1j * f / corner
    return jf / (1.0 + jf)


@dataclass
class FmcwSynth:
    """Synthesises the physical (calibrated-domain) cube of one radar, frame by frame.

    The output of :meth:`frame` is complex64 (loops, num_virtual, samples) in ADC counts
    before noise: what :class:`onboard_agent.radar.cube.CubeAssembler` returns from the
    hardware's bytes, up to noise and quantisation (see :mod:`onboard_agent.sim.radar.adc`).
    """

    radar: RadarConfig
    antenna: AntennaModel = field(init=False)
    _t_chirp: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        r = self.radar
        self.antenna = ANTENNAS[r.board]
        self._t_chirp = chirp_times(r)
        board = r.board_spec
        pos = board.virtual_positions(r.tx_order).astype(np.float64)
        keep = [m * board.num_rx + rx for m in range(r.num_tx) for rx in r.rx_indices]
        self._rowcol = pos[keep]  # (V, 2): row, col
        fs = r.sample_rate_ksps * 1e3
        self._tau = (np.arange(r.samples) - r.samples / 2.0) / fs
        self._fc = r.center_freq_ghz * 1e9
        self._slope = r.slope_mhz_us * 1e12
        self._pitch = self._fc / (self.antenna.design_freq_ghz * 1e9)
        self._gain = SYSTEM_COUNTS * 10 ** (-r.tx_backoff_db / 20) * 10 ** (
            (r.rx_gain_db - 30) / 20
        )
        self._hpf = (HPF1_KHZ[r.hpf1] * 1e3, HPF2_KHZ[r.hpf2] * 1e3)
        self._f_lpf = r.if_bandwidth_mhz * 1e6

    @property
    def chirp_times_s(self) -> np.ndarray:
        return self._t_chirp

    def element_gain(self, u: np.ndarray, scale: tuple[float, float] = (1.0, 1.0)
                     ) -> np.ndarray:
        """Two-way amplitude pattern for radar-frame unit vectors u (S,3) -> (S,); ``scale``
        multiplies the (col, row) exponents (:attr:`Impairments.pattern_scale`)."""
        bore = u[:, 2]
        cc = np.clip(bore / np.maximum(np.hypot(u[:, 0], bore), 1e-12), 0.0, 1.0)
        cr = np.clip(bore / np.maximum(np.hypot(u[:, 1], bore), 1e-12), 0.0, 1.0)
        g = cc ** (self.antenna.q_col * scale[0]) * cr ** (self.antenna.q_row * scale[1])
        return np.where(bore > 0, g, 0.0)

    def if_response(self, fb: np.ndarray) -> np.ndarray:
        """Complex IF filter response at beat frequencies fb (Hz): 2 HPFs and the anti-alias
        low-pass (8th-order Butterworth magnitude at the usable IF bandwidth)."""
        h = _first_order_hpf(fb, self._hpf[0]) * _first_order_hpf(fb, self._hpf[1])
        return h / np.sqrt(1.0 + (np.abs(fb) / self._f_lpf) ** 16)

    def _geometry(
        self, traj: Trajectory, t0: float, groups: list[Scatterers]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per-chirp ranges (Q,S), mid-frame range (S,), radar-frame direction (S,3), radial
        velocity (S,) for all scatterer groups."""
        tq = t0 + self._t_chirp
        t_mid = float(tq[len(tq) // 2])
        P = traj.position(tq)  # (Q,3)
        mid = Pose.of(traj, t_mid)
        ranges, r_mid, dirs, vrs = [], [], [], []
        for g in groups:
            if len(g) == 0:
                continue
            if g.body:
                rng = np.linalg.norm(g.pos, axis=1)
                ranges.append(np.broadcast_to(rng, (len(tq), len(g))))
                r_mid.append(rng)
                dirs.append(g.pos / rng[:, None])
                vrs.append(np.zeros(len(g)))
                continue
            dt = (tq - g.t_ref)[:, None, None]
            D = g.pos[None] + g.vel[None] * dt - P[:, None, :]  # (Q,S,3)
            ranges.append(np.sqrt(np.einsum("qsk,qsk->qs", D, D)))
            d_mid = g.pos + g.vel * (t_mid - g.t_ref) - mid.position
            rm = np.linalg.norm(d_mid, axis=1)
            r_mid.append(rm)
            # a point at the antenna itself (a floor touching the radar: on the ground) has
            # no direction; it is taken on the boresight instead of giving NaN
            u_w = np.where(rm[:, None] > 1e-9, d_mid / np.maximum(rm, 1e-9)[:, None],
                           mid.rotation[:, 2])
            dirs.append(u_w @ mid.rotation)
            vrs.append(np.einsum("sk,sk->s", g.vel - mid.velocity, u_w))
        if not ranges:
            z = np.zeros(0)
            return np.zeros((len(tq), 0)), z, np.zeros((0, 3)), z
        return (
            np.concatenate(ranges, axis=1),
            np.concatenate(r_mid),
            np.concatenate(dirs),
            np.concatenate(vrs),
        )

    def terms(self, traj: Trajectory, t0: float, groups: list[Scatterers],
              imp: Impairments) -> FrameTerms:
        """Per-scatterer terms of the frame starting at ``t0`` (shared by the fast path and
        the direct reference)."""
        R, rm, u, vr = self._geometry(traj, t0, groups)
        if R.shape[1] == 0:
            z = np.zeros(0)
            return FrameTerms(np.zeros(0, np.complex64), R, R, np.zeros((self.radar.num_virtual,
                                                                          0)), z)
        amp_all = np.concatenate([g.amp for g in groups if len(g)])
        fb = 2.0 * (self._slope * (R + imp.range_bias_m) + self._fc * vr[None, :]) / C  # (Q,S)
        amp = (
            amp_all
            * (self._gain * 10 ** (imp.gain_db / 20))
            * self.element_gain(u, imp.pattern_scale)
            / np.maximum(rm, 1e-3) ** 2
            * self.if_response(fb[len(fb) // 2])
        ).astype(np.complex64)
        carrier = np.mod(4.0 * math.pi * self._fc / C * R, 2.0 * math.pi)
        rowcol = self._rowcol if imp.position_error is None else self._rowcol + imp.position_error
        steer = -math.pi * self._pitch * (
            np.outer(rowcol[:, 1], u[:, 0]) + np.outer(rowcol[:, 0], u[:, 1])
        )
        return FrameTerms(amp, carrier, fb, steer, vr)

    def frame(
        self,
        traj: Trajectory,
        t0: float,
        groups: list[Scatterers],
        imp: Impairments | None = None,
    ) -> np.ndarray:
        """Noise-free cube (loops, V, samples) complex64 for the frame starting at ``t0`` s."""
        r = self.radar
        imp = imp or Impairments()
        L, ntx, nrx, N = r.loops_per_frame, r.num_tx, r.num_rx, r.samples
        Q = L * ntx
        tm = self.terms(traj, t0, groups, imp)
        fb = tm.beat_hz
        S = len(tm.amp)
        out = np.zeros((Q, nrx, N), dtype=np.complex64)
        if S == 0:
            return out.reshape(L, ntx * nrx, N)
        phase = tm.carrier_rad.astype(np.float32)
        carrier = np.empty((Q, S), dtype=np.complex64)
        carrier.real = np.cos(phase)
        carrier.imag = np.sin(phase)
        steer = np.exp(1j * tm.steer_rad).astype(np.complex64).reshape(ntx, nrx, S)
        coef = (carrier * tm.amp).reshape(L, ntx, 1, S) * steer[None]  # (L,ntx,nrx,S)
        coef = coef.reshape(Q, nrx, S)
        # blocks of chirps with a first-order beat-frequency expansion around each centre
        rate = float(np.max(np.abs(fb[-1] - fb[0]))) / max(Q - 1, 1)  # Hz per chirp
        tau_max = float(np.max(np.abs(self._tau)))
        half = FAST_TIME_PHASE_TOL / max(2 * math.pi * rate * tau_max, 1e-12)
        block = int(max(1, min(Q, math.floor(2 * half))))
        tau = self._tau.astype(np.float32)
        for b0 in range(0, Q, block):
            b1 = min(Q, b0 + block)
            qc = (b0 + b1 - 1) // 2
            fc_b = fb[qc]
            ph = np.mod(2 * math.pi * np.outer(fc_b, self._tau), 2 * math.pi).astype(np.float32)
            E = np.empty((S, N), dtype=np.complex64)
            E.real = np.cos(ph)
            E.imag = np.sin(ph)
            cb = coef[b0:b1].reshape(-1, S)
            acc = cb @ E
            if b1 - b0 > 1:
                dfb = (fb[b0:b1] - fc_b[None]).astype(np.float32)  # (B,S)
                cb1 = (coef[b0:b1] * (np.complex64(2j * math.pi) * dfb)[:, None, :]).reshape(
                    -1, S)
                acc = acc + cb1 @ (E * tau[None, :])
            out[b0:b1] = acc.reshape(b1 - b0, nrx, N)
        cube = out.reshape(L, ntx * nrx, N)
        if imp.channel_error is not None:
            cube = cube * imp.channel_error.astype(np.complex64)[None, :, None]
        return cube


def direct_frame(synth: FmcwSynth, traj: Trajectory, t0: float, groups: list[Scatterers],
                 imp: Impairments | None = None, chunk: int = 64) -> np.ndarray:
    """Plain reference: the signal model evaluated sample by sample (every chirp, channel,
    sample and scatterer, exact beat frequency per chirp), complex128. Slow; for tests and
    the benchmark ratio."""
    r = synth.radar
    imp = imp or Impairments()
    tm = synth.terms(traj, t0, groups, imp)
    L, ntx, nrx, N = r.loops_per_frame, r.num_tx, r.num_rx, r.samples
    Q = L * ntx
    slot = np.arange(Q) % ntx
    out = np.zeros((Q, nrx, N), dtype=np.complex128)
    tau = synth._tau
    for s0 in range(0, len(tm.amp), chunk):
        sl = slice(s0, s0 + chunk)
        steer = tm.steer_rad[:, sl].reshape(ntx, nrx, -1)[slot]  # (Q,nrx,s)
        ph = (tm.carrier_rad[:, None, None, sl] + steer[:, :, None, :]
              + 2 * math.pi * tm.beat_hz[:, None, None, sl] * tau[None, None, :, None])
        out += (tm.amp[sl].astype(np.complex128) * np.exp(1j * ph)).sum(axis=-1)
    cube = out.reshape(L, ntx * nrx, N)
    if imp.channel_error is not None:
        cube = cube * imp.channel_error[None, :, None]
    return cube
