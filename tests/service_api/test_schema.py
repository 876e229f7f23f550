"""schemathesis over the whole API of a live server with tight limits (so generated plans are tiny): every
operation, then stateful sequences along the OpenAPI links (upload -> getMesh, createScene -> getScene /
slice, createPlan -> getJob / cancelJob / events). No 500s, every response matches the schema."""

from __future__ import annotations

import pytest

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, settings  # noqa: E402

from .conftest import Server  # noqa: E402

# Schema-valid is not always acceptable here (a mesh file's bytes, a mesh id that was never uploaded): 422s for
# those are right, so the check that every schema-valid request is accepted is left out; all others run.
from schemathesis.specs.openapi.checks import positive_data_acceptance  # noqa: E402

EXCLUDED = [positive_data_acceptance]
FUZZ = settings(max_examples=15, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)


@pytest.fixture(scope="module")
def fuzz_server(tmp_path_factory):
    s = Server(tmp_path_factory.mktemp("fuzz") / "data", REACHGRASP_MAX_STEPS="50", REACHGRASP_MAX_N_GRASPS="2",
               REACHGRASP_MAX_RANK_GRASPS="4", REACHGRASP_MAX_BATCH="2", REACHGRASP_MAX_TIMEOUT_S="10",
               REACHGRASP_MAX_UPLOAD_BYTES="20000").start()
    yield s
    s.stop()


@pytest.fixture(scope="module")
def api_schema(fuzz_server):
    return schemathesis.openapi.from_url(fuzz_server.url + "/openapi.json")


def test_every_operation(api_schema):
    """Each operation's generated requests (schemathesis' pytest plugin does not run on this pytest, so the
    hypothesis loop is written out here)."""
    from hypothesis import given

    ops = [r.ok() for r in api_schema.get_all_operations()]
    assert len(ops) >= 15
    for op in ops:
        @FUZZ
        @given(case=op.as_strategy())
        def check(case):
            case.call_and_validate(timeout=60, excluded_checks=EXCLUDED)

        check()


def test_stateful_links(api_schema):
    from hypothesis.stateful import run_state_machine_as_test

    class Machine(api_schema.as_state_machine()):  # type: ignore[misc]
        def validate_response(self, response, case, additional_checks=None, **kwargs):
            case.validate_response(response, additional_checks=additional_checks, excluded_checks=EXCLUDED,
                                   transport_kwargs=kwargs or None)

    run_state_machine_as_test(Machine, settings=settings(max_examples=10, stateful_step_count=5, deadline=None,
                                                         suppress_health_check=list(HealthCheck), derandomize=True))
