"""The true dynamics: one integrator (``METHODS`` rk4, dop853), one touchdown locator, one
landing-error function; the plan evaluator of Eq. 33 and the plant's step use them."""
from mavguide.truth.dynamics import Dynamics, StepResult, touchdown_errors
from mavguide.truth.errors import Evaluation, errors_at_end
from mavguide.truth.evaluate import evaluate_control, evaluate_plan, simulate
from mavguide.truth.integrate import METHODS, TruthResult, integrate
from mavguide.truth.laws import COAST, HOLD, LINEAR, VECTOR, ThrustLaw

__all__ = ["COAST", "HOLD", "LINEAR", "METHODS", "VECTOR", "Dynamics", "Evaluation", "StepResult", "ThrustLaw",
           "TruthResult", "errors_at_end", "evaluate_control", "evaluate_plan", "integrate", "simulate",
           "touchdown_errors"]
