"""Estimator-based barrier shields for SISO plants with uncertain coefficients.

He, Thomas & Sentis, "Robust Estimator-Based Safety Verification: A Vector Norm Approach"
(ACC 2020), made sound for sampled data. Offline: :func:`synthesize` a :class:`Certificate`
with LMIs (30)-(34). Online: :class:`BarrierShield` bounds the barrier from ``u`` and ``y``
alone (35) and switches to the backup ``u = k y`` before the state can leave ``Ω_c``.
"""

from shields.certificate import Certificate as Certificate
from shields.configure import ShieldSettings as ShieldSettings
from shields.errors import (
    CertificateError as CertificateError,
)
from shields.errors import (
    CertificateFileError as CertificateFileError,
)
from shields.errors import (
    CertificateMismatchError as CertificateMismatchError,
)
from shields.errors import (
    InfeasibleSynthesisError as InfeasibleSynthesisError,
)
from shields.errors import (
    InvalidStateError as InvalidStateError,
)
from shields.errors import (
    PlantSpecError as PlantSpecError,
)
from shields.errors import (
    SampledDataError as SampledDataError,
)
from shields.errors import (
    ShieldConfigError as ShieldConfigError,
)
from shields.errors import (
    ShieldError as ShieldError,
)
from shields.interface import ControlInterface as ControlInterface
from shields.interface import LinearActionMap as LinearActionMap
from shields.interface import ObsOutputMap as ObsOutputMap
from shields.logic import ShieldCore as ShieldCore
from shields.plant import SafetySpec as SafetySpec
from shields.plant import UncertainPlant as UncertainPlant
from shields.problem import SynthesisProblem as SynthesisProblem
from shields.problem import load_problem as load_problem
from shields.synthesis import synthesize as synthesize
from shields.wrapper import BarrierShield as BarrierShield
from shields.wrapper import VectorBarrierShield as VectorBarrierShield
