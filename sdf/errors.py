"""The one error type that scene validation raises."""

from __future__ import annotations


def pointer(parts) -> str:
    """JSON Pointer (RFC 6901) for a sequence of keys and indices.

    >>> pointer(["children", 2, "radius"])
    '/children/2/radius'
    >>> pointer(["a/b", "m~n"]), pointer([])
    ('/a~1b/m~0n', '')
    """
    escaped = (str(p).replace("~", "~0").replace("/", "~1") for p in parts)
    return "".join("/" + p for p in escaped)


class SceneError(ValueError):
    """An invalid scene. ``errors`` lists every problem as {"pointer", "message", "kind"}.

    The pointer is a JSON Pointer into the scene (``/children/2/radius``); the message says what
    is wrong and what is allowed, so a person can fix it.

    >>> exc = SceneError.single(["children", 0, "radius"], "must be > 0", "greater_than")
    >>> exc.errors
    [{'pointer': '/children/0/radius', 'message': 'must be > 0', 'kind': 'greater_than'}]
    >>> print(exc)
    invalid scene (1 problem):
      /children/0/radius: must be > 0
    >>> isinstance(exc, ValueError)
    True
    """

    def __init__(self, errors: list[dict]):
        self.errors = errors
        lines = [f"{e['pointer'] or '/'}: {e['message']}" for e in errors]
        super().__init__(f"invalid scene ({len(errors)} problem{'s' if len(errors) != 1 else ''}):\n  "
                         + "\n  ".join(lines))

    @classmethod
    def single(cls, path, message: str, kind: str = "value_error") -> SceneError:
        return cls([{"pointer": pointer(path), "message": message, "kind": kind}])
