"""Type stubs of the native module robosync._robosync (see robosync/__init__.py for the docs)."""

import os
import pathlib
from typing import Any, Mapping, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

__version__: str
MODES: list[str]

ScenarioLike = Union[None, str, "os.PathLike[str]", Mapping[str, Any]]
SetLike = Union[None, Mapping[str, Any], Sequence[str]]
KeyLike = Union[None, str, "os.PathLike[str]", Mapping[str, Any]]
Pair = Sequence[float]

class ScenarioError(ValueError):
    """A scenario that cannot run; ``fields`` lists (field, value, allowed)."""

    fields: list[tuple[str, str, str]]

class SweepError(ValueError): ...
class ChaosKeyError(ValueError): ...
class LinkError(ValueError): ...

class FrameRefused(Exception):
    """A refused frame; ``reason`` is e.g. "replay", "authentication", "wrong_mode"."""

    reason: str

class Run:
    """One finished simulation."""

    @property
    def summary(self) -> dict[str, Any]:
        """summary.json as a dict (errors in m, energy in rad^2/s, wall_time_s in s)."""
    @property
    def robot_ids(self) -> list[str]: ...
    @property
    def wall_time_s(self) -> float:
        """Wall-clock time of the engine, s."""
    @property
    def scenario_toml(self) -> str: ...
    @property
    def steps(self) -> int: ...
    def series(self, robot_id: str) -> dict[str, npt.NDArray[np.float64]]:
        """Columns of timeseries.csv for one robot: t_s (s), x_m, y_m (m), theta_rad (rad),
        nu_mps (m/s), omega_radps (rad/s), xi_x_mps, xi_y_mps (m/s), error_m, ref_x_m,
        ref_y_m (m)."""
    def cipher_trace(self) -> dict[str, npt.NDArray[np.float64]]:
        """t_s (s), plain_x_m, encrypted_x_m, decrypted_x_m, wrong_key_x_m (m)."""
    def write(self, folder: Union[str, "os.PathLike[str]"], *, mcap: bool = False) -> pathlib.Path:
        """Writes the run folder (summary.json, timeseries.csv, figures) as `robosync run`."""

def run(
    scenario: ScenarioLike = None,
    *,
    preset: str = "paper",
    set: SetLike = None,
    threads: Optional[int] = None,
) -> Run: ...
def sweep(
    grid: Mapping[str, Sequence[float]],
    *,
    seeds: int = 1,
    scenario: ScenarioLike = None,
    preset: str = "paper",
    set: SetLike = None,
    threads: Optional[int] = None,
) -> list[dict[str, Any]]: ...
def keystream(n: int, key: KeyLike = None) -> npt.NDArray[np.float64]:
    """s(0) ... s(n-1) of the key (dimensionless)."""
def lyapunov(
    key: KeyLike = None, *, iterations: int = 100_000, transient: int = 1000
) -> dict[str, Any]:
    """exponents (nats/iteration, float64[4]), sum, mean_log_abs_det_jacobian, positive,
    iterations, transient."""
def sensitivity(
    key: KeyLike = None, *, threshold: float = 1e-3, max_iterations: int = 100_000
) -> dict[str, Any]:
    """first_bit_difference, first_propagated_difference, horizon (iterations) of a 1-ulp
    change of x_a1(0); threshold is on |delta s| (dimensionless)."""

class Sender:
    """Seals leader states into frames (the leader's end of one link direction)."""

    def __init__(
        self,
        mode: str,
        *,
        sender: int = 0,
        receiver: int = 1,
        fleet: Optional[str] = None,
        chaos_key: KeyLike = None,
        masking: str = "per_sample",
        psk: Union[None, bytes, str, "os.PathLike[str]"] = None,
        stream: Optional[int] = None,
        replay_window: int = 1024,
    ) -> None: ...
    def seal(
        self,
        position: Pair,
        velocity: Pair,
        acceleration: Optional[Pair] = None,
        *,
        timestamp_ns: int = 0,
    ) -> bytes:
        """position (m), velocity (m/s), acceleration (m/s^2), timestamp_ns (ns) -> frame."""
    def install_session(self, session_id: int, key: bytes, *, frame_limit: int = ...) -> None: ...
    @property
    def mode(self) -> str: ...
    @property
    def stream(self) -> Optional[int]: ...
    @property
    def next_sequence(self) -> Optional[int]: ...

class Receiver:
    """Opens frames (a follower's end of one link direction)."""

    def __init__(
        self,
        mode: str,
        *,
        sender: int = 0,
        receiver: int = 1,
        fleet: Optional[str] = None,
        chaos_key: KeyLike = None,
        masking: str = "per_sample",
        psk: Union[None, bytes, str, "os.PathLike[str]"] = None,
        replay_window: int = 1024,
    ) -> None: ...
    def open(self, frame: bytes) -> dict[str, Any]:
        """position (m), velocity (m/s), acceleration (m/s^2 or None), sequence,
        timestamp_ns (ns), stream, sender, epoch, mode; raises FrameRefused."""
    def install_session(self, session_id: int, key: bytes) -> None: ...
    @property
    def mode(self) -> str: ...
