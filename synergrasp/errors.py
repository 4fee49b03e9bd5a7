"""Typed exceptions of the library. The CLI turns each into one line on stderr and a non-zero exit."""


class SynergraspError(Exception):
    """Base class of every error caused by bad input or an impossible request."""


class SessionError(SynergraspError):
    """A session file cannot be read as asked (truncated, foreign, missing channel, bad encoding)."""


class DetectionError(SynergraspError):
    """Frames handed to the marker detector are malformed."""


class TrackingError(SynergraspError):
    """The tracker cannot calibrate or follow the hand."""


class DatabaseError(SynergraspError):
    """The grasp database cannot be opened or changed as asked."""


class FormatError(SynergraspError):
    """A file does not follow the format it claims (synergies, plan, report, external data)."""


class SynthesisError(SynergraspError):
    """A grasp cannot be synthesised as asked (impossible object, empty bounds, wrong hand)."""


class RobotError(SynergraspError):
    """A plan cannot be executed (unreachable pose, joint limit, singularity, bad plan)."""


class ClusterError(SynergraspError):
    """A compute cluster (Ray) cannot be started or reached, or a task cannot be run on it."""
