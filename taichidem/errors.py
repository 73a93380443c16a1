"""The errors taichidem raises, in one leaf module that imports nothing from the package, so that
any layer can raise or catch them without importing another. The modules that raised them first
re-export them (`from taichidem.scene import SceneError` keeps working).

A user's input (a scene, a folder, a checkpoint) that is refused is a SceneError; a backend that is
missing an ArchError; a run that blew up an InstabilityError; a stopped run Interrupted; rendering
that cannot run a RenderError.
"""
import signal


class SceneError(ValueError):
    """A scene is malformed. The message is one line: where, which key, and the fix."""

    def __init__(self, source: str, key: str, problem: str, fix: str = ""):
        self.source, self.key, self.problem, self.fix = source, key, problem, fix
        msg = f"{source}: {key}: {problem}"
        if fix:
            msg += f"; fix: {fix}"
        # one line whatever the input held: control characters (a key "\x1e", a newline) escaped
        super().__init__("".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in msg))


class ArchError(RuntimeError):
    """The asked-for backend (or CPU thread count) is not available on this machine."""


class InstabilityError(FloatingPointError):
    """The state went non-finite. The Simulation is left at the last good state (the step before),
    and the message names the step, the particle and the likely cause."""

    def __init__(self, message, step, time, particle, cause):
        super().__init__(message)
        self.step, self.time, self.particle, self.cause = step, time, particle, cause


class Interrupted(KeyboardInterrupt):
    """Ctrl-C, SIGTERM or SIGHUP during a run: a checkpoint was written; `taichidem run --resume DIR`
    continues. `signum` is the signal's number (the CLI exits with 128 + signum)."""

    def __init__(self, message, signum=signal.SIGINT):
        super().__init__(message)
        self.signum = int(signum)


class RenderError(RuntimeError):
    """Rendering was asked for but cannot run here (no Vulkan), or a movie could not be made. The
    message is one line with the fix. (taichidem.render re-exports it: the same class.)"""


class JobFailed(RuntimeError):
    """A job of a study (taichidem.runner) failed or was interrupted: the message is one line,
    with the job's log file."""
