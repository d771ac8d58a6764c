"""Exception types of the core, each naming what is wrong and where."""


class LipmMpcError(ValueError):
    """Base class of the errors the core raises on bad input."""


class PlanError(LipmMpcError):
    """A footstep plan is malformed or physically inconsistent.

    Attributes:
        field: The plan field at fault, e.g. ``steps[3].t``.
    """

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


class SettingsError(LipmMpcError):
    """A setting (ROS parameter) has an invalid value.

    Attributes:
        name: The setting's name, e.g. ``horizon_steps``.
    """

    def __init__(self, name: str, reason: str) -> None:
        super().__init__(f"{name}: {reason}")
        self.name = name
        self.reason = reason
