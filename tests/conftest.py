import os

from hypothesis import HealthCheck, settings

os.environ.setdefault("MPLBACKEND", "Agg")

# Every property test: ``GRANJAX_HYPOTHESIS=thorough`` runs 10 times the
# examples with a fresh seed (docs/reliability.md); the default profile is
# derandomized and sized for CI.
settings.register_profile("ci", max_examples=50, deadline=None, derandomize=True, database=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
settings.register_profile("thorough", max_examples=500, deadline=None, database=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
settings.load_profile(os.environ.get("GRANJAX_HYPOTHESIS", "ci"))

from granjax.x64 import enable_x64  # noqa: E402

enable_x64()
