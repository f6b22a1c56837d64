"""underhand: hand-object configuration estimation and in-hand manipulation planning.

Implements Hang, Bircher, Morgan and Dollar, "Hand-object configuration estimation using
particle filters for dexterous in-hand manipulation" (IJRR 2020) for tendon-driven
underactuated hands without joint encoders (Yale OpenHand Model O and Model T42).
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
