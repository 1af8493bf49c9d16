"""Robot designs: one module per design (its ``[robot]`` parser, model builder, length rule,
node radii and drawing), all registered here in :data:`~magchain.designs.registry.DESIGNS`.

A new design is a module with a class satisfying
:class:`~magchain.designs.registry.RobotDesign` (and its frozen robot dataclass) plus one
``register(...)`` line below.
"""

from .ball_chain import BallChainDesign
from .registry import register
from .rods import ParticleRodDesign, TipMagnetRodDesign

register(BallChainDesign())
register(TipMagnetRodDesign())
register(ParticleRodDesign())
