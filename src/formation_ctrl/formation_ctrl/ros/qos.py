"""QoS profiles shared by every node of the stack (see docs/design.md)."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Stack topics: reliable, and transient local so that a late-matching subscriber (a recorder,
#: a neighbour that discovered us a moment later) still receives the first messages. The
#: history is deep because a reliable KEEP_LAST writer drops samples a slow reader (a
#: recorder, a test probe on a busy machine) has not acknowledged once the history is full:
#: 20000 samples are 100 s of a 200 Hz topic (memory is allocated as samples arrive).
STACK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=20000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

#: The newest sample only, reliable and transient local (a late subscriber still gets it).
#: One profile, three uses, named for readability at the call sites:
LATEST_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
#: /clock: a late subscriber gets the current time; rclpy's time source (best effort,
#: volatile) matches it.
CLOCK_QOS = LATEST_QOS
#: Real-time inputs (a controller's odometry, Twist commands): a backlog would feed the loop
#: stale data.
#: One-shot state (a recorder's "ready"): the last message, kept for late subscribers.
LATCHED_QOS = LATEST_QOS
