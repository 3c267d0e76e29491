"""The type stubs and annotations: a program using the whole API passes mypy --strict."""

import subprocess
import sys
import textwrap

PROGRAM = textwrap.dedent("""
    import numpy as np
    import numpy.typing as npt
    import robosync

    run: robosync.Run = robosync.run(set={"duration_s": 1.0, "metrics.settle_s": 0.5})
    series: dict[str, npt.NDArray[np.float64]] = run.series("leader")
    error_m: float = run.summary["robots"]["leader"]["error_rms_m"]
    folder = run.write("out/typed").resolve()
    rows = robosync.sweep({"link.period_s": [0.02, 0.05]}, seeds=2)
    params: dict[str, float] = rows[0]["params"]
    s: npt.NDArray[np.float64] = robosync.chaos.keystream(8, None)
    spectrum = robosync.chaos.lyapunov(iterations=1000)
    horizon = robosync.chaos.sensitivity(threshold=1e-3)["horizon"]
    tx = robosync.link.Sender("aead", psk=bytes(32), fleet="f")
    frame: bytes = tx.seal((0.0, 0.0), (1.0, 0.0), timestamp_ns=5)
    rx = robosync.link.Receiver("aead", psk=bytes(32), fleet="f")
    try:
        state = rx.open(frame)
    except robosync.link.FrameRefused as e:
        reason: str = e.reason
    try:
        robosync.run("nope.toml")
    except robosync.ScenarioError as e:
        fields: list[tuple[str, str, str]] = e.fields
""")


def test_the_api_type_checks_with_mypy_strict(tmp_path):
    path = tmp_path / "typed.py"
    path.write_text(PROGRAM)
    p = subprocess.run([sys.executable, "-m", "mypy", "--strict", "--no-incremental", str(path)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
