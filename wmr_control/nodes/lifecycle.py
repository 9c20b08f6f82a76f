"""Managed (lifecycle) variants of the nodes, as Nav2 runs its servers (REP-2002 states).

A node class here is written once, plain: ``__init__`` declares its parameters and calls
:func:`start`, which for a plain node validates them and runs the node's ``setup()`` (its
publishers, subscriptions, timers and state) at once. :func:`managed` makes the same class a
``rclpy.lifecycle.LifecycleNode`` (executable ``<name>_managed``) in which:

- **configure** validates the parameters (a bad value fails the transition with its reason;
  the node stays unconfigured) and runs ``setup()``;
- **activate** enables the publishers (managed: silent while inactive), lets subscriptions and
  timers through and calls the node's ``activated()`` if it has one; a latched (transient
  local) message published while inactive goes out now, so a late ``path`` is not lost;
- **deactivate** calls the node's ``halt()`` while it can still publish (the motors to 0 V, a
  zero wheel-speed reference: what ``diff_drive_controller`` does on deactivate), then
  silences it: callbacks are dropped until the next activate;
- **cleanup** destroys everything ``setup()`` made and drops the state it set; **shutdown**
  halts an active node first.

The standard services (``~/change_state``, ``~/get_state``, ``~/get_available_states``,
``~/get_available_transitions``) and ``~/transition_event`` are rclpy's own. ``autostart``
(a parameter of the managed variant, as Nav2's lifecycle manager's) configures and activates
the node right after it is constructed.
"""

from __future__ import annotations

import functools
import traceback
from collections.abc import Callable
from typing import Any, TypeVar

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.lifecycle import LifecycleNode, LifecyclePublisher, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy

from wmr_control.base.spec import ParameterError

N = TypeVar("N", bound=Node)
MANAGED_SUFFIX = "_managed"  # executable of the managed variant: sim_plant_managed, ...


def is_managed(node: Node) -> bool:
    """Whether ``node`` is the managed variant (its setup waits for configure)."""
    return isinstance(node, LifecycleNode)


def is_active(node: Node) -> bool:
    """Whether ``node`` does its work now: a plain node always, a managed one when active."""
    return not is_managed(node) or node._is_active


def as_own(node: Any, fn: Callable[..., Any], *args: Any) -> Any:
    """Run ``fn`` so that what it creates on ``node`` is the node's own (a managed node's:
    gated by its state, destroyed at cleanup), called from outside setup() and parameter
    changes (sim_plant's release from its owner)."""
    capture = getattr(node, "_capture", None)
    return capture(fn, *args) if capture is not None else fn(*args)


def start(node: Any) -> None:
    """The end of a node's ``__init__``: a plain node sets itself up now (ParameterError for
    bad values, as before); a managed one waits for configure."""
    if not is_managed(node):
        node.setup()


class LatchedLifecyclePublisher(LifecyclePublisher):
    """A managed publisher of a latched topic: the last message published while inactive goes
    out on activate (a late joiner of a transient-local topic expects it)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.held: Any = None

    def publish(self, msg: Any) -> None:
        if not self.is_activated:
            self.held = msg
        super().publish(msg)

    def on_activate(self, state: Any) -> TransitionCallbackReturn:
        result = super().on_activate(state)
        if self.held is not None:
            msg, self.held = self.held, None
            super().publish(msg)
        return result


OWNED_PRUNE = 64  # entries of a managed node's owned list before the dead ones are dropped


def _alive(node: Node, entity: Any) -> bool:
    """Whether ``entity`` is still one of ``node``'s publishers, subscriptions, timers or
    services."""
    return any(entity in group for group in (node.publishers, node.subscriptions, node.timers,
                                             node.services))


def _destroy_managed_publisher(node: Any, pub: Any) -> None:
    node._managed_entities.discard(pub)
    Node.destroy_publisher(node, pub)


def _logged(transition: Callable) -> Callable:
    """A transition callback whose exception is logged (rclpy turns it into ERROR silently)."""
    @functools.wraps(transition)
    def run(self: Any, state: Any) -> TransitionCallbackReturn:
        try:
            return transition(self, state)
        except Exception:
            self.get_logger().error(f"{transition.__name__}: {traceback.format_exc()}")
            raise
    return run


def managed(plain: type[N]) -> type[N]:
    """The managed variant of the plain node class ``plain`` (see the module's docstring)."""

    class Managed(plain, LifecycleNode):  # type: ignore[valid-type, misc]
        __doc__ = f"{plain.__name__}, managed: set up at configure, silent unless active."

        def __init__(self, **kwargs: Any) -> None:
            self._owned: list[tuple[Callable[[Any], Any], Any]] = []  # (destroy, entity)
            self._is_active = False
            self._capturing = False
            super().__init__(**kwargs)  # plain.__init__: parameters declared, no setup
            apply = self.params._on_apply
            if apply is not None:  # what a parameter change makes is the node's own too
                self.params._on_apply = lambda settings: self._capture(apply, settings)
            self._baseline = set(vars(self)) | {"_baseline"}
            self.declare_parameter("autostart", False, ParameterDescriptor(
                description="configure and activate at start (as Nav2's lifecycle manager's "
                            "autostart); read at start", read_only=True))
            if self.get_parameter("autostart").value:
                if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                    raise ParameterError("autostart: configure failed (the log says why)")
                if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
                    raise ParameterError("autostart: activate failed (the log says why)")

        def _capture(self, fn: Callable[..., Any], *args: Any) -> Any:
            """Run ``fn`` with what it creates owned by the node (gated, destroyed at
            cleanup); what anyone else creates on the node meanwhile is not."""
            outer, self._capturing = self._capturing, True
            try:
                return fn(*args)
            finally:
                self._capturing = outer

        @property
        def _loaded(self) -> bool:
            return self.params.settings is not None

        # What setup() creates is owned: gated by the state, destroyed at cleanup ----------

        def create_publisher(self, msg_type: Any, topic: str, qos: Any, **kwargs: Any) -> Any:
            if not self._owning:  # rclpy's own (parameter events): not managed
                return Node.create_publisher(self, msg_type, topic, qos, **kwargs)
            latched = getattr(qos, "durability", None) == DurabilityPolicy.TRANSIENT_LOCAL
            cls = LatchedLifecyclePublisher if latched else LifecyclePublisher
            pub = Node.create_publisher(self, msg_type, topic, qos, publisher_class=cls,
                                        **kwargs)
            self.add_managed_entity(pub)
            if self._is_active:
                pub.on_activate(None)  # made while active (by a parameter change)
            self._own(_destroy_managed_publisher, pub)
            return pub

        def create_subscription(self, msg_type: Any, topic: str, callback: Callable,
                                qos: Any, **kwargs: Any) -> Any:
            if not self._owning:
                return Node.create_subscription(self, msg_type, topic, callback, qos, **kwargs)
            sub = Node.create_subscription(self, msg_type, topic, self._gated(callback), qos,
                                           **kwargs)
            self._own(Node.destroy_subscription, sub)
            return sub

        def create_timer(self, period: float, callback: Callable, *args: Any,
                         **kwargs: Any) -> Any:
            if not self._owning:
                return Node.create_timer(self, period, callback, *args, **kwargs)
            timer = Node.create_timer(self, period, self._gated(callback), *args, **kwargs)
            self._own(Node.destroy_timer, timer)
            return timer

        def create_service(self, srv_type: Any, name: str, callback: Callable,
                           **kwargs: Any) -> Any:
            if not self._owning:  # rclpy's parameter services
                return Node.create_service(self, srv_type, name, callback, **kwargs)
            service = Node.create_service(self, srv_type, name, callback, **kwargs)
            self._own(Node.destroy_service, service)
            return service

        def _gated(self, callback: Callable) -> Callable:
            def gated(*args: Any) -> Any:
                if self._is_active:
                    return callback(*args)
                return None
            return gated

        @property
        def _owning(self) -> bool:
            """Whether what is created now is the node's own: made by setup() or by a
            parameter change (not rclpy's, not an owner's timer such as a spin's ticker)."""
            return self._capturing

        def _own(self, destroy: Callable[[Any, Any], Any], entity: Any) -> None:
            if len(self._owned) >= 2 * OWNED_PRUNE:  # forget what the node destroyed itself
                self._owned = [(d, e) for d, e in self._owned if _alive(self, e)]
            self._owned.append((destroy, entity))

        def _drop(self) -> None:
            """Destroy what setup() made (after the node's ``teardown()``, if any) and forget
            the state it set; whatever fails, nothing of it is left running."""
            teardown = getattr(self, "teardown", None)
            if teardown is not None:
                try:
                    teardown()
                except Exception as exc:  # logged; what setup() made goes all the same
                    self.get_logger().error(f"teardown: {type(exc).__name__}: {exc}")
            owned, self._owned = self._owned, []
            for destroy, entity in reversed(owned):
                destroy(self, entity)  # one already destroyed by the node: a no-op
            for name in set(vars(self)) - self._baseline:
                delattr(self, name)
            self.params.unload()

        # Transitions ------------------------------------------------------------------------

        @_logged
        def on_configure(self, state: Any) -> TransitionCallbackReturn:
            try:
                self.params.load()
            except ParameterError as exc:
                self.get_logger().error(f"configure: invalid parameters: {exc}")
                return TransitionCallbackReturn.FAILURE
            self._capturing = True
            try:
                self.setup()
            except Exception as exc:  # a half set-up node is undone, and says why
                self._capturing = False
                self.get_logger().error(f"configure failed: {type(exc).__name__}: {exc}")
                self._drop()
                return TransitionCallbackReturn.FAILURE
            self._capturing = False
            return super().on_configure(state)

        @_logged
        def on_activate(self, state: Any) -> TransitionCallbackReturn:
            result = super().on_activate(state)  # the managed publishers enabled
            self._is_active = True
            activated = getattr(self, "activated", None)
            if activated is not None:
                activated()
            return result

        @_logged
        def on_deactivate(self, state: Any) -> TransitionCallbackReturn:
            self._halt()
            self._is_active = False
            return super().on_deactivate(state)

        @_logged
        def on_cleanup(self, state: Any) -> TransitionCallbackReturn:
            self._drop()
            return super().on_cleanup(state)

        @_logged
        def on_shutdown(self, state: Any) -> TransitionCallbackReturn:
            if self._is_active:
                self._halt()
                self._is_active = False
            if self._loaded:
                self._drop()
            return TransitionCallbackReturn.SUCCESS

        @_logged
        def on_error(self, state: Any) -> TransitionCallbackReturn:
            self._is_active = False
            if self._loaded:
                self._drop()
            return TransitionCallbackReturn.SUCCESS

        def _halt(self) -> None:
            halt = getattr(self, "halt", None)
            if halt is not None:
                halt()

        def shutdown(self) -> None:
            """The process ends: an active node halts as on deactivate (an inactive one has)."""
            if self._is_active:
                self._halt()

    Managed.__name__ = Managed.__qualname__ = f"Managed{plain.__name__}"
    Managed.__module__ = plain.__module__
    return Managed
