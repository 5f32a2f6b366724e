"""diva: Direct Value Learning.

The core (``features``, ``ranking``, ``transition``, ``model``, ``controller``,
``logs``) imports neither pymunk nor ``diva_gym``: it runs on a real robot's
camera logs. ``diva.experiments`` and the ``diva`` command use the simulator.
"""

from arena.actions import Action

__all__ = ["Action"]
__version__ = "0.2.0"
