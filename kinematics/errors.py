"""Invalid inputs, each naming the field it is found in, so that a caller can point at it."""
from __future__ import annotations

__all__ = ["GeometryError", "InputError"]


class InputError(ValueError):
    """An invalid input.

    Parameters
    ----------
    field : str or None
        The input at fault, by the name the function takes it under
        (``"joint_path"``, ``"start"``...); None for the input as a whole.
    message : str
    """

    def __init__(self, field: str | None, message: str):
        super().__init__(message)
        self.field = field

    def __reduce__(self):
        # Pickled across processes: rebuilt from both arguments, not only the message.
        return type(self), (self.field, str(self))


class GeometryError(InputError):
    """An invalid manipulator geometry; ``field`` is the Geometry field at fault (``"base"``, ``"rho_min"``...)."""
