"""The memory estimate of a run's logs (docs/contract.md, Every command): every log the run
reads counts, each once, however often it is read."""

from __future__ import annotations

import pytest

from rip_cli.core.csvtable import LOG_BYTES_PER_BYTE, LOG_BYTES_PER_ROW, check_log_memory
from rip_cli.core.errors import InputError
from rip_cli.core.transaction import Transaction

LOG = b"t,alpha,beta,v\n" + b"0.000,0.1,0.2,0.3\n" * 20_000
OTHER = LOG.replace(b"0.3\n", b"0.4\n")
ONE = LOG_BYTES_PER_ROW * LOG.count(b"\n") + LOG_BYTES_PER_BYTE * len(LOG)  # bytes one log needs


@pytest.fixture
def room_for_one_and_a_half(monkeypatch):
    monkeypatch.setenv("RIP_MAX_MEMORY_MB", str(1.5 * ONE / 1e6))


def test_a_log_read_twice_counts_once(room_for_one_and_a_half):
    with Transaction() as run:
        check_log_memory(LOG, "log a.csv")
        check_log_memory(LOG, "log a.csv")  # the report reads its logs again
        assert run.log_rows == LOG.count(b"\n")


def test_two_logs_count_both_and_name_the_pool(room_for_one_and_a_half):
    with Transaction():
        check_log_memory(LOG, "log a.csv")
        with pytest.raises(InputError, match=r"log b.csv .*with the 20,001 lines of the logs read before it"):
            check_log_memory(OTHER, "log b.csv")
