"""The package's own exceptions.

Every error raised at a public boundary names the field, the value received and the fix,
so that a researcher can correct a layout file or a command line without reading the source.
"""

from __future__ import annotations


class SharedAutonomyError(Exception):
    """Base class of every error this package raises on purpose."""


class ConfigError(SharedAutonomyError, ValueError):
    """A setting (from a file, a flag or a constructor) is out of its allowed range."""


class LayoutError(ConfigError):
    """A layout file or `Layout` object is malformed or inconsistent."""


class InvalidActionError(SharedAutonomyError, ValueError):
    """An action that the current state's mask forbids was asked to be executed."""


class DependencyNotInstalled(SharedAutonomyError, ImportError):
    """An optional dependency a feature needs is missing; the message names the extra.

    >>> print(DependencyNotInstalled("Ray", "ray"))
    Ray is not installed: pip install 'shared-autonomy[ray]'
    """

    def __init__(self, what: str, extra: str, detail: str = "") -> None:
        self.what, self.extra, self.detail = what, extra, detail
        suffix = f" ({detail})" if detail else ""
        super().__init__(f"{what} is not installed: pip install 'shared-autonomy[{extra}]'{suffix}")

    def __reduce__(self) -> tuple[type[DependencyNotInstalled], tuple[str, str, str]]:
        # Rebuilt from its arguments, so that it crosses a process pool or Ray intact.
        return (type(self), (self.what, self.extra, self.detail))


class UnreachablePose(SharedAutonomyError, ValueError):
    """A cell's pose is outside what the arm can reach (no inverse-kinematics solution)."""


class StudyIncomplete(SharedAutonomyError, RuntimeError):
    """A study stopped before every run finished; rerunning the same command resumes it."""


class RobotLost(SharedAutonomyError, RuntimeError):
    """The robot did not report that it carried out a call (no arrival within the time limit,
    or it reported a failure): the episode stops, and the step under way is not recorded."""
