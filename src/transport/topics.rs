//! Topic names and QoS (SPEC §2.4): a namespace prefix (default `/empower`)
//! so two runs can share a domain.

/// Delivery guarantees of a topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Late joiners receive the last message (reliable, transient-local,
    /// keep-last 1 on both ends).
    pub latched: bool,
    /// A full subscriber queue drops its oldest message instead of making
    /// the publisher wait (latched topics always do).
    pub lossy: bool,
    /// Messages a subscriber may queue: for streams, beyond it the publisher
    /// waits (reliable); for latched topics 1 (the newest only), or a few
    /// for a recorder that must not miss any.
    pub depth: usize,
    /// Latched topics only: a publish never waits. A message the transport
    /// cannot send yet is held back (replaced by a newer one) and sent
    /// when it can, so one unreachable subscriber holds back only itself
    /// (ros2: a sender thread per publisher; local and iceoryx2 latched
    /// topics never wait anyway).
    pub never_waits: bool,
}

impl Qos {
    /// Whether a full queue overwrites instead of blocking.
    pub fn keep_last(&self) -> bool {
        self.latched || self.lossy
    }
}

impl Qos {
    /// Data every consumer must see (transitions): a reader more than
    /// `depth` behind makes the publisher wait.
    pub const STREAM: Qos = Qos {
        latched: false,
        lossy: false,
        // Deep enough for a burst sent before an iceoryx2 subscriber has
        // connected to a new publisher (iceoryx2 drops what does not fit
        // then; a connected subscriber gets backpressure instead).
        depth: 64,
        never_waits: false,
    };
    /// Small messages watched by monitors that poll (stats, evaluations):
    /// deep queues, so a slow viewer never stalls training.
    pub const MONITOR: Qos = Qos {
        latched: false,
        lossy: false,
        depth: 256,
        never_waits: false,
    };
    pub const LATCHED: Qos = Qos {
        latched: true,
        lossy: true,
        depth: 1,
        never_waits: false,
    };
    /// One env worker's own copy of the weights (`policy/worker_<id>`,
    /// ros2 runs of several workers): latched, and the learner never waits
    /// for it, so a worker behind a cut link holds back only itself.
    pub const OWN_LATCHED: Qos = Qos {
        latched: true,
        lossy: true,
        depth: 1,
        never_waits: true,
    };
    /// A hint that saves work when it arrives and nothing when it does
    /// not (the policy rows of a batch): never makes a publisher wait.
    pub const HINT: Qos = Qos {
        latched: false,
        lossy: true,
        depth: 16,
        never_waits: false,
    };
    /// Node states (`/diagnostics`), repeated every second: a slow or
    /// stuck reader loses old ones and never blocks a publisher.
    pub const STATUS: Qos = Qos {
        latched: false,
        lossy: true,
        depth: 64,
        never_waits: false,
    };
}

/// The ROS 2 diagnostics topic: shared by every run (statuses carry their
/// run id and namespace), not under a run's namespace.
pub const DIAGNOSTICS: &str = "/diagnostics";

/// A topic: full name (e.g. `/empower/policy`), ROS type and QoS.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topic {
    pub name: String,
    /// `empower_msgs/msg/<Type>`.
    pub ros_type: String,
    pub qos: Qos,
}

/// The topics of one run under a namespace.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topics {
    pub namespace: String,
}

impl Default for Topics {
    fn default() -> Self {
        Topics {
            namespace: "/empower".into(),
        }
    }
}

impl Topics {
    pub fn new(namespace: &str) -> Topics {
        let ns = namespace.trim_end_matches('/');
        let ns = if ns.starts_with('/') {
            ns.to_string()
        } else {
            format!("/{ns}")
        };
        Topics { namespace: ns }
    }

    fn topic<M: crate::msgs::Message>(&self, rel: &str, qos: Qos) -> Topic {
        Topic {
            name: format!("{}/{rel}", self.namespace),
            ros_type: M::ros_type(),
            qos,
        }
    }

    pub fn grid_map(&self) -> Topic {
        self.topic::<crate::msgs::GridMap>("grid_map", Qos::LATCHED)
    }
    pub fn empowerment_map(&self) -> Topic {
        self.topic::<crate::msgs::EmpowermentMap>("empowerment_map", Qos::LATCHED)
    }
    pub fn transitions_raw(&self) -> Topic {
        self.topic::<crate::msgs::TransitionBatch>("transitions/raw", Qos::STREAM)
    }
    pub fn transitions_rewarded(&self) -> Topic {
        self.topic::<crate::msgs::TransitionBatch>("transitions/rewarded", Qos::STREAM)
    }
    pub fn policy(&self) -> Topic {
        self.topic::<crate::msgs::PolicyWeights>("policy", Qos::LATCHED)
    }
    /// Worker `id`'s own weights: what `policy` carries, for that worker
    /// alone (see [`Qos::OWN_LATCHED`]; not recorded, a copy).
    pub fn policy_of(&self, id: u32) -> Topic {
        self.topic::<crate::msgs::PolicyWeights>(&format!("policy/worker_{id}"), Qos::OWN_LATCHED)
    }
    /// The env workers' policy rows (not recorded: see `PolicyRows.msg`).
    pub fn policy_rows(&self) -> Topic {
        self.topic::<crate::msgs::PolicyRows>("policy_rows", Qos::HINT)
    }
    pub fn eval(&self) -> Topic {
        self.topic::<crate::msgs::EvalResult>("eval", Qos::MONITOR)
    }
    pub fn stats(&self) -> Topic {
        self.topic::<crate::msgs::TrainStats>("stats", Qos::MONITOR)
    }

    /// The gridworld as `nav_msgs/OccupancyGrid` (walls 100, free 0).
    pub fn map(&self) -> Topic {
        self.topic::<crate::msgs::OccupancyGrid>("map", Qos::LATCHED)
    }
    /// The pre-training reward's empowerment map as an OccupancyGrid.
    pub fn empowerment_grid(&self) -> Topic {
        self.topic::<crate::msgs::OccupancyGrid>("empowerment_grid", Qos::LATCHED)
    }
    /// Recent state visitation as an OccupancyGrid, refreshed every second.
    pub fn visits(&self) -> Topic {
        self.topic::<crate::msgs::OccupancyGrid>("visits", Qos::LATCHED)
    }

    /// Node states of every run (`diagnostic_msgs/DiagnosticArray`).
    pub fn diagnostics() -> Topic {
        Topic {
            name: DIAGNOSTICS.into(),
            ros_type: <crate::msgs::DiagnosticArray as crate::msgs::Message>::ros_type(),
            qos: Qos::STATUS,
        }
    }

    /// A topic's name relative to the namespace (`transitions/raw`).
    pub fn relative<'a>(&self, name: &'a str) -> &'a str {
        name.strip_prefix(self.namespace.as_str())
            .and_then(|r| r.strip_prefix('/'))
            .unwrap_or(name)
    }

    /// Every topic of a run (what the recorder subscribes to).
    pub fn all(&self) -> Vec<Topic> {
        vec![
            self.grid_map(),
            self.empowerment_map(),
            self.transitions_raw(),
            self.transitions_rewarded(),
            self.policy(),
            self.eval(),
            self.stats(),
            self.map(),
            self.empowerment_grid(),
            self.visits(),
        ]
    }
}
