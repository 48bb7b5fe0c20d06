"""Core: errors, the status vocabulary, atomic output and path checks.

Everything else in the toolkit builds on this subpackage, and it imports nothing of ours. It owns
the one ``Status`` enum (with the explicit maps from IPOPT and cvxpy statuses), the two error
classes (``InputError`` for bad input, exit 2; ``SolverError`` for a backend that broke), and
the atomic writers that every command uses so that a crash never leaves a half-written file,
the one output-path check and the locked, manifest-tracked publisher of an output folder
(``OutputSet``, see ``docs/reliability.md``), the progress reporter of long work, and the one
bisection for monotone yes/no predicates (``bisect_largest``).
"""

from ._cores import cap_workers, usable_cores
from ._csv import format_column, write_csv_columns
from ._errors import InputError, SolverError
from ._interrupt import Terminated, check_interrupt, handle_sigterm, interruptible
from ._io import (
    atomic_savefig,
    atomic_write,
    atomic_write_csv,
    atomic_write_json,
    atomic_write_set,
    atomic_write_text,
    check_writable_dir,
    json_clean,
)
from ._lock import folder_lock, set_lock
from ._outputs import (
    OutputSet,
    PublishResult,
    read_manifest,
    recover_output_set,
    verify_output_set,
)
from ._paths import check_distinct_outputs, check_output_file
from ._progress import Progress, format_duration, note
from ._search import bisect_largest
from ._status import (
    CVXPY_STATUS,
    IPOPT_STATUS,
    SQP_STATUS,
    Status,
    check_status,
    deprecated_alias,
    map_status,
)

__all__ = [
    "InputError", "SolverError", "Status", "map_status", "check_status", "deprecated_alias",
    "IPOPT_STATUS", "SQP_STATUS", "CVXPY_STATUS",
    "atomic_write", "atomic_write_text", "atomic_write_set", "atomic_write_json",
    "atomic_write_csv", "atomic_savefig", "check_writable_dir", "json_clean",
    "OutputSet", "PublishResult", "check_output_file", "check_distinct_outputs", "folder_lock",
    "set_lock", "read_manifest", "recover_output_set", "verify_output_set", "Progress",
    "format_duration", "note",
    "bisect_largest", "format_column", "write_csv_columns", "interruptible", "check_interrupt",
    "Terminated", "handle_sigterm", "usable_cores", "cap_workers",
]
