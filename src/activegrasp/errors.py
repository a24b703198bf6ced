"""One error root for the whole package.

The CLI turns :class:`InputError` into a one-line message and exit code 2, every other
:class:`ActiveGraspError` into exit code 1.
"""


class ActiveGraspError(Exception):
    """Root of every error this package raises on purpose."""


class InputError(ActiveGraspError, ValueError):
    """The user gave something we cannot accept (bad argument, unknown object, bad file)."""


class UnknownObjectError(InputError):
    """An object name that no registry knows."""


class MeshError(InputError):
    """A mesh folder or mesh file that cannot be used."""


class DatasetError(InputError):
    """A dataset file of another format or version, or one that does not match the request."""


class PerceptionError(InputError):
    """A point cloud from which no object representation can be built."""


class SimulationError(ActiveGraspError):
    """The physics could not do what was asked (not the user's fault)."""


class ModelError(InputError):
    """A model checkpoint of another format or version, or one that cannot be read."""


class ParameterError(InputError):
    """A parameter of a library call has a value it cannot take. ``param`` names it as the library
    does (``scenes_per_object``); the CLI maps it to its flag (``--scenes-per-object``)."""

    def __init__(self, param: str, problem: str) -> None:
        self.param = param
        self.problem = problem
        super().__init__(f"{param} {problem}")

    def __reduce__(self):  # pickles (a worker that raises it reports it, not a broken pool): rebuilt from both parts
        return (type(self), (self.param, self.problem))
