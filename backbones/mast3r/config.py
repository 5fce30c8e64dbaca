"""``Mast3rConfig``: the official ``AsymmetricMASt3R`` constructor arguments (DUSt3R's plus the descriptor head's).

MASt3R is DUSt3R with the ``catmlp+dpt`` head, so everything DUSt3R accepts is accepted here, parsed by the same
literal parser (``args.model = "AsymmetricMASt3R(...)"``, no ``eval``) and checked by the same rules. Defaults are
the official ones, except ``head_type`` / ``output_mode``, which default to the released checkpoint's
``'catmlp+dpt'`` / ``'pts3d+desc24'`` (the only head this family implements), and ``pos_embed`` as in DUSt3R.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Optional, Tuple

from ..dust3r.config import ARCHITECTURE_FIELDS, CONF_MODES, ConfigError, Dust3rConfig, _check_mode

__all__ = ["Mast3rConfig", "HEAD_TYPE"]

HEAD_TYPE = "catmlp+dpt"


@dataclass
class Mast3rConfig(Dust3rConfig):
    """The keyword arguments of the official ``AsymmetricMASt3R`` (see :class:`~..dust3r.config.Dust3rConfig`).

    Attributes:
        two_confs: the descriptors get their own confidence channel (else ``desc_conf`` is a copy of ``conf``).
        desc_conf_mode: ``(mode, vmin, vmax)`` of that confidence; None means ``conf_mode``, as upstream.
        desc_mode: how descriptors are normalised; must contain ``'norm'`` (L2 over the descriptor channels).
    """

    constructor_name = "AsymmetricMASt3R"
    architecture_fields = ARCHITECTURE_FIELDS + ("two_confs", "desc_conf_mode", "desc_mode")
    mode_fields = ("depth_mode", "conf_mode", "desc_conf_mode")

    head_type: str = HEAD_TYPE
    output_mode: str = "pts3d+desc24"
    two_confs: bool = False
    desc_conf_mode: Optional[Tuple[str, float, float]] = None
    desc_mode: str = "norm"

    def _check_head(self) -> None:
        if self.head_type != HEAD_TYPE:
            raise ConfigError(f"head_type must be {HEAD_TYPE!r} (the MASt3R head implemented here), "
                              f"got {self.head_type!r}")
        self._check_dpt_depth()
        if not re.fullmatch(r"pts3d\+desc[1-9]\d*", str(self.output_mode)):
            raise ConfigError(f"output_mode must be 'pts3d+desc<N>' such as 'pts3d+desc24', got {self.output_mode!r}")
        if not isinstance(self.two_confs, bool):
            raise ConfigError(f"two_confs must be True or False, got {self.two_confs!r}")
        if not isinstance(self.desc_mode, str) or "norm" not in self.desc_mode:
            raise ConfigError(f"desc_mode must contain 'norm' (the official code raises otherwise), "
                              f"got {self.desc_mode!r}")
        if self.desc_conf_mode is not None:
            _check_mode(self.desc_conf_mode, "desc_conf_mode", CONF_MODES)

    @property
    def desc_dim(self) -> int:
        """Descriptor channels (``int(output_mode[10:])``, as upstream)."""
        return int(self.output_mode[len("pts3d+desc"):])

    @property
    def effective_desc_conf_mode(self) -> Tuple[str, float, float]:
        return self.desc_conf_mode if self.desc_conf_mode is not None else self.conf_mode
