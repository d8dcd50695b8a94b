"""A base for env transforms whose keys live in an ``_AcceptedKeys`` dataclass."""
from __future__ import annotations

from dataclasses import fields
from typing import Any, TypeVar

from tensordict.utils import NestedKey
from torchrl.envs.transforms import Transform

KeyedT = TypeVar("KeyedT", bound="KeyedTransform")


class KeyedTransform(Transform):
    """A :class:`~torchrl.envs.transforms.Transform` configured through ``set_keys``.

    Subclasses define a dataclass ``_AcceptedKeys`` of key defaults and
    :meth:`_keys_changed`, which derives ``in_keys`` / ``out_keys`` from :attr:`keys`
    (as TorchRL's losses do with ``tensor_keys``).
    """

    _AcceptedKeys: type

    @property
    def keys(self) -> Any:
        """The keys in use (see :meth:`set_keys`)."""
        return self._keys

    def set_keys(self: KeyedT, **kwargs: NestedKey) -> KeyedT:
        """Changes keys by name, e.g. ``set_keys(desired_goal="goal")``; returns the transform.

        Raises:
            ValueError: an unknown key name.
        """
        if "_keys" not in self.__dict__:
            self._keys = self._AcceptedKeys()
        known = {f.name for f in fields(self._AcceptedKeys)}
        unknown = set(kwargs) - known
        if unknown:
            raise ValueError(f"unknown keys {sorted(unknown)}; accepted: {sorted(known)}.")
        for name, key in kwargs.items():
            setattr(self._keys, name, key)
        self._keys_changed()
        return self

    def _keys_changed(self) -> None:
        raise NotImplementedError
