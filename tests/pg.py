"""PostgreSQL for the tests: one server for the whole run, a fresh database for each test.

The server is ``SLAM_TEST_POSTGRES`` (a URL) when set, else a throwaway cluster
started from the server binaries on this machine. Without either, the tests
that need it skip, except in CI (``CI=true``), where they fail: CI installs the
server, and a run that skipped them would pass without having tested them.

Import the fixtures into a conftest to use them::

    from tests.pg import postgres_server, postgres_url  # noqa: F401
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from slam_service.testing_pg import ExternalServer, PostgresCluster, server_binaries

ENVIRONMENT = "SLAM_TEST_POSTGRES"


@pytest.fixture(scope="session")
def postgres_server() -> Iterator[PostgresCluster | ExternalServer]:
    """The run's server; a :class:`PostgresCluster` (which tests may stop and start) unless one was named."""
    if os.environ.get(ENVIRONMENT):
        server: PostgresCluster | ExternalServer = ExternalServer(os.environ[ENVIRONMENT])
    elif server_binaries() is None:
        reason = f"no PostgreSQL: neither {ENVIRONMENT} nor initdb and pg_ctl on this machine"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"{reason}; CI must install the server (.ci/run)")
        pytest.skip(reason)
    else:
        server = PostgresCluster()
    try:
        yield server
    finally:
        server.close()


@pytest.fixture
def postgres_url(postgres_server: PostgresCluster | ExternalServer) -> str:
    """The URL of a new, empty database for this test."""
    return postgres_server.create_database()


@pytest.fixture
def postgres_cluster(postgres_server: PostgresCluster | ExternalServer) -> PostgresCluster:
    """The run's own cluster, for the tests that stop and start it (not a server someone else runs)."""
    if not isinstance(postgres_server, PostgresCluster):
        pytest.skip(f"{ENVIRONMENT} names a server these tests must not stop")
    return postgres_server
