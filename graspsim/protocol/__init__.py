"""Running grasp attempts: the Rig (scene, camera, sensors, IK, executor; no policy), one attempt as a pure
function, the run directory and its journal, and the backends that schedule attempts.

    from graspsim.protocol import Rig, run_attempt
    record = run_attempt(Rig(AttemptConfig()), policy, seed=0, index=3)
"""

from graspsim.protocol.attempt import run_attempt
from graspsim.protocol.backends import Backend, ProcessPoolBackend, SerialBackend
from graspsim.protocol.journal import RunDirectory
from graspsim.protocol.request import RunRequest
from graspsim.protocol.rig import NEEDS, Rig
from graspsim.protocol.runner import run_protocol
from graspsim.protocol.seeds import attempt_rng, sensor_rng
from graspsim.records import read_journal

__all__ = [
    "NEEDS",
    "Backend",
    "ProcessPoolBackend",
    "Rig",
    "RunDirectory",
    "RunRequest",
    "SerialBackend",
    "attempt_rng",
    "read_journal",
    "run_attempt",
    "run_protocol",
    "sensor_rng",
]
