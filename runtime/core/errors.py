"""The runtime's small exception tree: each error carries the fact a person needs.

The CLI turns a `DwdError` into one line on stderr and exit code 2. `MisuseError`
is not one: a bug in the program keeps its traceback.
"""


class DwdError(Exception):
    """Base of every error the operator should see as one line."""


class StaleModuleError(DwdError):
    """A generated module is out of date, foreign or damaged: run `make generate`."""


class BusFault(DwdError):
    """The CAN bus or a motor on it misbehaved in a way the caller must handle."""


class RefusedCommand(DwdError):
    """An operator request that the current state does not allow, with the reason."""


class ConfigError(DwdError):
    """A bad command-line value or configuration file."""


class MisuseError(RuntimeError):
    """The program used an object in a way its state does not allow (a closed driver, a tick
    before start, a NaN command): a bug in the caller, never an operator's refused request."""
