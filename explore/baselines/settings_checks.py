"""The range checks that the planners' settings dataclasses run in their ``__post_init__``."""


def check_at_least(settings: object, low: float, *names: str) -> None:
    """Refuse the first of the fields ``names`` of ``settings`` whose value is below ``low``.

    Raises:
        ValueError: naming the setting, e.g. ``GreedyFrontierSettings.block=0 must be >= 1``.
    """
    for name in names:
        value = getattr(settings, name)
        if value < low:
            raise ValueError(f"{type(settings).__name__}.{name}={value!r} must be >= {low:g}")


def check_within(settings: object, name: str, low: float, high: float) -> None:
    """Refuse the field ``name`` of ``settings`` unless ``low <= value <= high``.

    Raises:
        ValueError: naming the setting.
    """
    value = getattr(settings, name)
    if not low <= value <= high:
        raise ValueError(
            f"{type(settings).__name__}.{name}={value!r} must be in [{low:g}, {high:g}]"
        )
