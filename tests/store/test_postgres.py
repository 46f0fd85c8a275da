"""What only the PostgreSQL store does: replicas on one database, a server that goes away and comes back."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from typing import Any, cast
from urllib.parse import urlsplit

import psycopg
import pytest

from slam_service.store import (
    KeyedRequest,
    SeqTaken,
    SessionMissing,
    SessionRecord,
    Store,
    StoredStep,
    StoreError,
    open_store,
)
from slam_service.store.postgres import SCHEMA_VERSION, PostgresStore
from slam_service.testing_pg import ExternalServer, PostgresCluster, TcpProxy, _free_port
from tests.store import rows


def record(session_id: str, tenant: str = "") -> SessionRecord:
    return SessionRecord(session_id, None, "{}", 1.0, tenant)


@pytest.fixture
def replicas(postgres_url: str) -> Iterator[list[Store]]:
    """Two stores on one database, as two replicas of the service would hold."""
    pair = [open_store(postgres_url), open_store(postgres_url)]
    yield pair
    for store in pair:
        store.close()


def race(*calls: Callable[..., Any]) -> list[Any]:
    """Run the calls at once (released together by a barrier); each one's result or exception."""
    start = threading.Barrier(len(calls))
    outcomes: list[object] = [None] * len(calls)

    def run(i: int) -> None:
        start.wait()
        try:
            outcomes[i] = calls[i]()
        except Exception as error:
            outcomes[i] = error

    threads = [threading.Thread(target=run, args=(i,)) for i in range(len(calls))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return outcomes


def test_a_postgresql_url_opens_a_shared_store(postgres_url: str) -> None:
    store = open_store(postgres_url)
    assert isinstance(store, PostgresStore) and not store.exclusive  # replicas must check for others' steps
    store.close()


def test_two_replicas_racing_on_one_seq_store_exactly_one(replicas: list[Store]) -> None:
    a, b = replicas
    a.create_session(record("s"))
    for seq in range(20):
        outcomes = race(
            lambda seq=seq: a.append_steps("s", seq, rows(f"a{seq}")),
            lambda seq=seq: b.append_steps("s", seq, rows(f"b{seq}")),
        )
        assert sorted(type(o).__name__ for o in outcomes) == ["NoneType", "SeqTaken"], outcomes
        winner = "a" if outcomes[0] is None else "b"
        assert a.get_step("s", seq) == b.get_step("s", seq) == StoredStep(f"{winner}{seq}")
    assert a.count_steps("s") == b.count_steps("s") == 20


def test_two_replicas_racing_with_one_idempotency_key_make_one_session(replicas: list[Store]) -> None:
    a, b = replicas
    for n in range(10):
        key = f"k{n}"
        outcomes = race(
            lambda n=n, key=key: a.create_session(record(f"a{n}", "alice"), idempotency_key=key),
            lambda n=n, key=key: b.create_session(record(f"b{n}", "alice"), idempotency_key=key),
        )
        made = [o for o in outcomes if o is None]
        found = [o for o in outcomes if isinstance(o, KeyedRequest)]
        assert len(made) == 1 and len(found) == 1, outcomes
        first = "a" if outcomes[0] is None else "b"
        assert found[0] == KeyedRequest(f"{first}{n}", None, 0)
    assert a.count_sessions("alice") == 10


def test_two_replicas_racing_with_one_key_for_steps_store_them_once(replicas: list[Store]) -> None:
    a, b = replicas
    a.create_session(record("s"))
    outcomes = race(
        lambda: a.append_steps("s", 0, rows("a0", "a1"), idempotency_key="d"),
        lambda: b.append_steps("s", 0, rows("b0", "b1"), idempotency_key="d"),
    )
    assert sorted(map(repr, outcomes)) == ["KeyedRequest(session_id='s', first_seq=0, count=2)", "None"]
    assert a.count_steps("s") == 2


def test_a_delete_through_one_replica_is_session_missing_through_the_other(replicas: list[Store]) -> None:
    a, b = replicas
    a.create_session(record("s"))
    b.append_steps("s", 0, rows("s0"))
    assert a.delete_session("s")
    call: Callable[[], object]
    for call in (
        lambda: b.append_steps("s", 1, rows("s1")),
        lambda: b.append_steps("s", 0, rows("s0")),
        lambda: b.load_steps("s", 1),
        lambda: b.count_steps("s"),
        lambda: b.get_step("s", 1),
        lambda: b.put_snapshot("s", 1, "v1", b"x"),
    ):
        with pytest.raises(SessionMissing):
            call()


def test_a_replica_sees_the_steps_another_stored(replicas: list[Store]) -> None:
    a, b = replicas
    a.create_session(record("s"))
    a.append_steps("s", 0, rows("s0", "s1", "s2"))
    assert b.count_steps("s") == 3 and b.load_steps("s", 1) == rows("s1", "s2")
    with pytest.raises(SeqTaken):
        b.append_steps("s", 2, rows("late"))  # a replica whose engine has 2 steps


def test_a_server_stopped_mid_use_is_a_store_error_at_once_and_the_store_works_again_when_it_is_back(
    postgres_cluster: PostgresCluster,
) -> None:
    url = postgres_cluster.create_database()
    store = PostgresStore(url, timeout=2.0)
    store.create_session(record("s"))
    for seq in range(20):
        store.append_steps("s", seq, rows(f"s{seq}"))
    store.ping()
    postgres_cluster.stop("immediate")  # a crash of the server: no checkpoint, recovery at start
    try:
        with pytest.raises(StoreError):
            store.ping()  # a readiness check says so
        # A pooled connection that died, then the calls while the server stays down (one a probe).
        for call in [lambda: store.append_steps("s", 20, rows("lost"))] * 3 + [lambda: store.load_steps("s")] * 3:
            began = time.monotonic()
            with pytest.raises(StoreError) as error:
                call()
            assert error.value.__cause__ is not None  # the driver's words, for the 503's detail
            assert time.monotonic() - began < 1.0  # at once, not the pool's 2 s wait
            time.sleep(0.1)
    finally:
        postgres_cluster.start()
    began = time.monotonic()
    while True:  # the service's clients retry after their 503s meanwhile
        try:
            store.append_steps("s", 20, rows("after"))
            break
        except StoreError:
            assert time.monotonic() - began < 3.0, "the store did not recover after the server came back"
            time.sleep(0.05)
    assert store.load_steps("s") == rows(*(f"s{seq}" for seq in range(20)), "after")  # nothing acknowledged lost
    store.close()


def test_a_quick_restart_of_the_server_costs_at_most_one_failed_call(postgres_cluster: PostgresCluster) -> None:
    url = postgres_cluster.create_database()
    store = PostgresStore(url)
    store.create_session(record("s"))
    postgres_cluster.stop("immediate")
    postgres_cluster.start()
    outcomes = []
    for seq in range(5):
        try:
            store.append_steps("s", store.count_steps("s"), rows(f"s{seq}"))
            outcomes.append("stored")
        except StoreError:
            outcomes.append("503")
    assert outcomes.count("503") <= 1 and outcomes[-3:] == ["stored"] * 3, outcomes
    store.close()


def test_an_unreachable_server_is_a_store_error_within_the_timeout() -> None:
    began = time.monotonic()
    with pytest.raises(StoreError, match=r"cannot open postgresql://nobody@127\.0\.0\.1"):
        PostgresStore(f"postgresql://nobody:secret@127.0.0.1:{_free_port()}/slam", timeout=1.0)
    assert time.monotonic() - began < 5.0


def test_the_error_names_the_database_but_not_its_password(postgres_url: str) -> None:
    store = open_store(postgres_url)
    with psycopg.connect(postgres_url, autocommit=True) as admin:
        admin.execute("DROP TABLE steps CASCADE")
    with pytest.raises(StoreError) as error:
        store.count_steps("s")
    assert "postgresql://postgres@127.0.0.1" in str(error.value)
    store.close()
    with pytest.raises(StoreError) as error:
        PostgresStore(postgres_url.replace("postgres@", "postgres:hunter2@").replace("/slam_", "/nothere_"))
    assert "hunter2" not in str(error.value)


def test_a_statement_held_up_by_a_lock_fails_after_the_statement_timeout(postgres_url: str) -> None:
    store = PostgresStore(postgres_url, statement_timeout=0.5)
    store.create_session(record("s"))
    with psycopg.connect(postgres_url) as blocker:  # an operator's transaction holding the table
        blocker.execute("LOCK TABLE steps IN ACCESS EXCLUSIVE MODE")
        began = time.monotonic()
        with pytest.raises(StoreError, match="statement timeout"):
            store.append_steps("s", 0, rows("s0"))
        assert time.monotonic() - began < 3.0
    store.append_steps("s", 0, rows("s0"))  # the lock gone, the same call succeeds
    store.close()


def test_the_schema_is_versioned_made_once_and_a_newer_one_refused(postgres_url: str) -> None:
    open_store(postgres_url).close()
    open_store(postgres_url).close()  # a second start finds it made
    with psycopg.connect(postgres_url, autocommit=True) as admin:
        assert admin.execute("SELECT version FROM slam_schema").fetchall() == [(SCHEMA_VERSION,)]
        admin.execute("UPDATE slam_schema SET version = 99")
    with pytest.raises(StoreError, match="version 99, made by a newer slam-service"):
        open_store(postgres_url)


def test_replicas_starting_together_make_the_schema_once(postgres_url: str) -> None:
    outcomes = race(*[lambda: open_store(postgres_url) for _ in range(4)])
    assert all(isinstance(o, PostgresStore) for o in outcomes), outcomes
    for store in outcomes:
        store.close()
    with psycopg.connect(postgres_url) as admin:
        assert admin.execute("SELECT version FROM slam_schema").fetchall() == [(SCHEMA_VERSION,)]


@pytest.fixture
def proxied(postgres_server: PostgresCluster | ExternalServer) -> Iterator[tuple[TcpProxy, str]]:
    """A database reached through a proxy on loopback, which the test may cut or freeze."""
    url = postgres_server.create_database()
    proxy = TcpProxy(cast(int, urlsplit(url).port))
    yield proxy, proxy.url_of(url)
    proxy.close()


def stores_again_within(store: Store, seconds: float) -> None:
    began = time.monotonic()
    while True:
        try:
            store.append_steps("s", store.count_steps("s"), rows("again"))
            return
        except StoreError:
            assert time.monotonic() - began < seconds, f"the store did not work again within {seconds} s"
            time.sleep(0.05)


def test_a_cut_between_store_and_database_is_a_store_error_at_once_and_healed_when_the_path_is_back(
    proxied: tuple[TcpProxy, str]
) -> None:
    proxy, url = proxied
    store = PostgresStore(url)
    store.create_session(record("s"))
    store.append_steps("s", 0, rows("s0"))
    proxy.cut()
    for _ in range(3):
        began = time.monotonic()
        with pytest.raises(StoreError):
            store.append_steps("s", 1, rows("s1"))
        assert time.monotonic() - began < 1.0
    with pytest.raises(StoreError):
        store.ping()
    proxy.restore()
    stores_again_within(store, 3.0)
    store.ping()
    assert store.load_steps("s") == rows("s0", "again")
    store.close()


def test_a_database_that_acknowledges_but_never_answers_fails_the_call_at_its_deadline(
    proxied: tuple[TcpProxy, str]
) -> None:
    """Neither the server's statement_timeout nor TCP ends this wait: the store's own deadline does."""
    proxy, url = proxied
    store = PostgresStore(url, statement_timeout=0.5, timeout=2.0)
    store.create_session(record("s"))
    proxy.freeze()
    began = time.monotonic()
    with pytest.raises(StoreError):
        store.append_steps("s", 0, rows("s0"))
    assert 0.9 < time.monotonic() - began < 2.0  # the deadline, 2 x 0.5 s, and its watchdog's 0.25 s poll
    proxy.restore()
    stores_again_within(store, 5.0)
    store.close()


def backends(url: str) -> set[int]:
    """The server processes serving ``url``'s database, but for the one asking."""
    with psycopg.connect(url) as admin:
        rows = admin.execute(
            "SELECT pid FROM pg_stat_activity WHERE datname = current_database() AND pid <> pg_backend_pid()"
        ).fetchall()
    return {pid for (pid,) in rows}


def test_a_pool_too_small_for_the_load_is_a_store_error_but_not_an_outage(postgres_url: str) -> None:
    store = PostgresStore(postgres_url, pool_size=1, timeout=0.5)
    store.create_session(record("s"))
    before = backends(postgres_url)
    with psycopg.connect(postgres_url) as blocker:
        blocker.execute("LOCK TABLE steps IN ACCESS EXCLUSIVE MODE")
        holder = threading.Thread(target=lambda: store.append_steps("s", 0, rows("s0")))  # holds the one connection
        holder.start()
        waiting = "SELECT count(*) FROM pg_locks WHERE NOT granted"
        deadline = time.monotonic() + 30
        while cast(Any, blocker.execute(waiting).fetchone())[0] == 0:  # until the holder's insert waits on the lock
            assert time.monotonic() < deadline and holder.is_alive()
            time.sleep(0.01)
        with pytest.raises(StoreError, match="couldn't get a connection"):
            store.count_steps("s")
        blocker.rollback()
    holder.join()
    assert store.count_steps("s") == 1
    assert backends(postgres_url) == before  # the same connection: no outage declared, no new pool
    store.close()
