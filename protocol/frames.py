"""Frozen dataclasses for one DTrack measurement frame (one UDP datagram).

Units follow the DTrack manual: positions in mm, Euler angles in degrees, rotation matrices
dimensionless, covariances in mm² (positions) and rad² (angles), timestamps in seconds.

Rotation matrices arrive column-wise on the wire (``b0 … b8``); every ``rotation`` here is an
ordinary row-major 3x3 tuple, ``R[i][j]`` = row *i*, column *j*, so that
``room = R @ body + position``.

Which line type a value came from: see the field docstrings of :class:`Frame`. Counts that the
SDK uses to pad its vectors (``6dcal``, ``6df2``/``6dmt2``/``6dmtr``/``6dj`` *Ncal*, ``glcal``)
are kept as ``calibrated_*`` fields; the tuples themselves hold only what the datagram lists.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = [
    "Body",
    "CameraStatus",
    "Covariance",
    "Finger",
    "Flystick",
    "Frame",
    "Hand",
    "HumanJoint",
    "HumanModel",
    "InertialBody",
    "Marker",
    "Mat3",
    "MeasurementReference",
    "MeasurementTool",
    "SystemStatus",
    "Ts2",
    "UnknownLine",
    "Vec3",
]

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]

ZERO3: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class Ts2:
    """The ``ts2`` line (DTrack ≥ 3.1, SDK 2.9): an extended timestamp.

    ``sec``: Unix time in s; ``usec``: µs within that second; ``latency_usec``: the controller's
    latency estimate in µs. ``Frame.timestamp`` is derived as ``sec % 86400 + usec / 1e6``.
    """

    sec: int
    usec: int
    latency_usec: int

    @property
    def seconds_since_midnight(self) -> float:
        """The SDK's ``ts2`` → ``ts`` mapping (UTC midnight), in s."""
        return (self.sec % 86400) + self.usec / 1e6


@dataclass(frozen=True, slots=True)
class Body:
    """A standard 6DOF body from the ``6d`` line.

    ``quality`` 0..1 (-1 = not tracked, used only for padded bodies); ``position`` in mm;
    ``rotation`` row-major 3x3; ``angles`` the Euler angles η θ φ in degrees
    (R = Rx(η)·Ry(θ)·Rz(φ)); the matrix is authoritative.
    """

    id: int
    quality: float
    position: Vec3
    rotation: Mat3
    angles: Vec3 = ZERO3


@dataclass(frozen=True, slots=True)
class Marker:
    """A single 3DOF marker from the ``3d`` line: ``id`` (from 1), ``quality`` 0..1, mm."""

    id: int
    quality: float
    position: Vec3


@dataclass(frozen=True, slots=True)
class Covariance:
    """The ``6dcov`` entry for body ``id``: a 6x6 pose covariance.

    ``reference``: the reference point in mm. ``upper``: the 21 upper-triangle values,
    row-major including the diagonal, dimensions (x, y, z in mm; η, θ, φ in rad).
    """

    id: int
    reference: Vec3
    upper: tuple[float, ...]

    @property
    def matrix(self) -> tuple[tuple[float, ...], ...]:
        """The full symmetric 6x6 matrix (mm², mm·rad, rad²)."""
        full = [[0.0] * 6 for _ in range(6)]
        k = 0
        for i in range(6):
            for j in range(i, 6):
                full[i][j] = full[j][i] = self.upper[k]
                k += 1
        return tuple(tuple(row) for row in full)


@dataclass(frozen=True, slots=True)
class Flystick:
    """A Flystick from ``6df2`` (current) or ``6df`` (old format).

    ``buttons[j]`` is button j (0 front, 1..n-1 right to left); ``joystick`` the analog values
    in [-1, 1] (0 horizontal, 1 vertical). For the old ``6df`` line there are always 8 buttons
    (the 8-bit mask) and the joystick is derived from the hat-switch bits as the SDK does
    (:func:`hat_joystick`); ``angles`` (degrees) is set only for ``6df`` lines that carry them.
    An untracked Flystick has ``quality`` -1 and zero pose, but valid buttons.
    """

    id: int
    quality: float
    position: Vec3
    rotation: Mat3
    buttons: tuple[bool, ...] = ()
    joystick: tuple[float, ...] = ()
    angles: Vec3 | None = None


@dataclass(frozen=True, slots=True)
class MeasurementTool:
    """A Measurement Tool from ``6dmt2`` (current) or ``6dmt`` (old format, 4 buttons).

    ``position`` is the tool tip (mm). ``radius``: tip radius in mm and ``covariance``: the
    6 upper-triangle position covariance values ``s11 s12 s13 s22 s23 s33`` in mm²; both are
    ``None`` for the old ``6dmt`` format.
    """

    id: int
    quality: float
    position: Vec3
    rotation: Mat3
    buttons: tuple[bool, ...] = ()
    radius: float | None = None
    covariance: tuple[float, ...] | None = None


@dataclass(frozen=True, slots=True)
class MeasurementReference:
    """A tracked Measurement Tool reference body from ``6dmtr`` (mm, row-major rotation)."""

    id: int
    quality: float
    position: Vec3
    rotation: Mat3


@dataclass(frozen=True, slots=True)
class Finger:
    """One finger of a ``gl`` hand (thumb, index, middle, ring, pinky in that order).

    ``position``: fingertip in mm; ``rotation``: the outermost phalanx; lengths and the tip
    radius in mm, the two joint angles in degrees.
    """

    position: Vec3
    rotation: Mat3
    tip_radius: float
    outer_length: float
    outer_middle_angle: float
    middle_length: float
    middle_inner_angle: float
    inner_length: float


@dataclass(frozen=True, slots=True)
class Hand:
    """A Fingertracking hand from ``gl``: ``side`` 0 = left, 1 = right; pose of the back of
    the hand (mm, row-major rotation)."""

    id: int
    quality: float
    side: int
    position: Vec3
    rotation: Mat3
    fingers: tuple[Finger, ...] = ()


@dataclass(frozen=True, slots=True)
class HumanJoint:
    """One joint of an ART-Human model (``6dj``): pose in room coordinates (mm), ``angles``
    the deprecated joint-relative angles in degrees."""

    id: int
    quality: float
    position: Vec3
    angles: Vec3
    rotation: Mat3


@dataclass(frozen=True, slots=True)
class HumanModel:
    """An ART-Human model from ``6dj``."""

    id: int
    joints: tuple[HumanJoint, ...] = ()


@dataclass(frozen=True, slots=True)
class InertialBody:
    """A hybrid optical-inertial body from ``6di``.

    ``state``: 0 not tracked, 1 inertial, 2 optical, 3 both; ``error``: drift estimate in
    degrees (meaningful only during inertial tracking).
    """

    id: int
    state: int
    error: float
    position: Vec3
    rotation: Mat3


@dataclass(frozen=True, slots=True)
class CameraStatus:
    """Per-camera counts of the ``st`` line (group 2); ``max_intensity`` 0..10."""

    id: int
    reflections: int
    reflections_used: int
    max_intensity: int


@dataclass(frozen=True, slots=True)
class SystemStatus:
    """The ``st`` line: general counts (group 0), message counts since boot (group 1) and
    per-camera status (group 2)."""

    cameras: int
    tracked_bodies: int
    tracked_markers: int
    camera_errors: int = 0
    camera_warnings: int = 0
    other_errors: int = 0
    other_warnings: int = 0
    infos: int = 0
    camera_status: tuple[CameraStatus, ...] = ()
    #: how many status groups the line held (the SDK reads at most 3, in id order).
    groups: int = 3


@dataclass(frozen=True, slots=True)
class UnknownLine:
    """A line whose type is not known (kept, never fatal): ``keyword`` and the whole ``text``."""

    keyword: str
    text: str


@dataclass(frozen=True, slots=True)
class Frame:
    """One DTrack measurement frame.

    ``frame``: the ``fr`` counter (unsigned 32 bit). ``timestamp``: seconds since (UTC)
    midnight from ``ts``, or from ``ts2`` as ``sec % 86400 + usec / 1e6``; ``None`` without
    either (the SDK reports -1).

    ``bodies`` are the bodies *listed in the* ``6d`` *line*, i.e. the tracked ones, in line
    order; untracked bodies are absent (the SDK pads them with quality -1 up to
    ``calibrated_bodies``, see :func:`protocol.parser.padded_bodies`). ``markers`` the ``3d``
    markers in line order.

    ``line_order`` records the line keywords as they appeared so that ``format_frame`` can
    reproduce a datagram byte for byte; it does not take part in equality.
    """

    frame: int
    timestamp: float | None = None
    bodies: tuple[Body, ...] = ()
    markers: tuple[Marker, ...] = ()
    ts2: Ts2 | None = None
    #: ``6dcal`` count: standard bodies + old-format Flysticks and Measurement Tools.
    calibrated_bodies: int | None = None
    covariances: tuple[Covariance, ...] = ()
    flysticks: tuple[Flystick, ...] = ()
    #: ``6df2`` *Ncal*; ``None`` when the Flysticks came from an old ``6df`` line.
    calibrated_flysticks: int | None = None
    measurement_tools: tuple[MeasurementTool, ...] = ()
    #: ``6dmt2`` *Ncal* (the SDK ignores it); ``None`` for an old ``6dmt`` line.
    calibrated_measurement_tools: int | None = None
    measurement_references: tuple[MeasurementReference, ...] = ()
    calibrated_measurement_references: int | None = None
    hands: tuple[Hand, ...] = ()
    #: ``glcal`` count.
    calibrated_hands: int | None = None
    humans: tuple[HumanModel, ...] = ()
    calibrated_humans: int | None = None
    inertial_bodies: tuple[InertialBody, ...] = ()
    status: SystemStatus | None = None
    unknown_lines: tuple[UnknownLine, ...] = ()
    line_order: tuple[str, ...] = field(default=(), compare=False)


def hat_joystick(mask: int) -> tuple[float, float]:
    """The SDK's mapping of an old ``6df`` button mask's hat bits onto joystick values."""
    x = -1.0 if mask & 0x20 else (1.0 if mask & 0x80 else 0.0)
    y = -1.0 if mask & 0x10 else (1.0 if mask & 0x40 else 0.0)
    return (x, y)
