"""The runtime kernel: actors, the Zenoh bus, keys, clock, configs, launcher, supervisor."""

from moka_rt.runtime.actor import Actor, JobResult, NoConfig
from moka_rt.runtime.clock import Clock, LockstepClock, LockstepDriver, RealtimeClock
from moka_rt.runtime.config import LoadedConfig, load_config
from moka_rt.runtime.context import ActorContext
from moka_rt.runtime.errors import (
    BadReply,
    CallError,
    CallTimeout,
    ConfigError,
    GoalError,
    NoSuchActor,
    RemoteError,
)
from moka_rt.runtime.goals import GoalContext, GoalHandle
from moka_rt.runtime.keys import Keys
from moka_rt.runtime.subscription import Subscription

__all__ = [
    "Actor",
    "ActorContext",
    "BadReply",
    "CallError",
    "CallTimeout",
    "Clock",
    "ConfigError",
    "GoalContext",
    "GoalError",
    "GoalHandle",
    "JobResult",
    "Keys",
    "LoadedConfig",
    "LockstepClock",
    "LockstepDriver",
    "NoConfig",
    "NoSuchActor",
    "RealtimeClock",
    "RemoteError",
    "Subscription",
    "load_config",
]
