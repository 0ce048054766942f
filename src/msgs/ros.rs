//! The standard ROS 2 interfaces `empower` publishes beside its own:
//! `std_msgs/Header` and `diagnostic_msgs/DiagnosticArray` (node states on
//! `/diagnostics`, so rqt and Foxglove show them). Definitions follow the
//! stock `.msg` files field for field.

use super::{Cdr, CdrError, CdrReader, CdrWriter, Message, Time, TIME_MSG};
use serde::{Deserialize, Serialize};

const STD_HEADER_MSG: &str = "# Standard metadata for higher-level stamped data types.\n\
builtin_interfaces/Time stamp\n\
# Transform frame with which this data is associated.\n\
string frame_id\n";

const KEY_VALUE_MSG: &str = "# What to label this value when viewing.\n\
string key\n\
# A value to track over time.\n\
string value\n";

const STATUS_MSG: &str =
    "# This message holds the status of an individual component of the robot.\n\
\n\
# Possible levels of operations.\n\
byte OK=0\n\
byte WARN=1\n\
byte ERROR=2\n\
byte STALE=3\n\
\n\
# Level of operation enumerated above.\n\
byte level\n\
# A description of the test/component reporting.\n\
string name\n\
# A description of the status.\n\
string message\n\
# A hardware unique string.\n\
string hardware_id\n\
# An array of values associated with the status.\n\
KeyValue[] values\n";

const ARRAY_MSG: &str =
    "# This message is used to send diagnostic information about the state of the robot.\n\
std_msgs/Header header # for timestamp\n\
DiagnosticStatus[] status # an array of components being reported on\n";

cdr_struct!(
    /// `std_msgs/Header`.
    StdHeader { stamp: Time, frame_id: String }
);

cdr_struct!(
    /// `diagnostic_msgs/KeyValue`.
    KeyValue { key: String, value: String }
);

cdr_struct!(
    /// `diagnostic_msgs/DiagnosticStatus`.
    DiagnosticStatus {
        level: u8,
        name: String,
        message: String,
        hardware_id: String,
        values: Vec<KeyValue>,
    }
);

impl DiagnosticStatus {
    pub const OK: u8 = 0;
    pub const WARN: u8 = 1;
    pub const ERROR: u8 = 2;
    pub const STALE: u8 = 3;

    /// The value of `key`, if present.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.values
            .iter()
            .find(|kv| kv.key == key)
            .map(|kv| kv.value.as_str())
    }
}

cdr_struct!(
    /// `diagnostic_msgs/DiagnosticArray`.
    DiagnosticArray { header: StdHeader, status: Vec<DiagnosticStatus> }
);

impl Message for DiagnosticArray {
    const NAME: &'static str = "DiagnosticArray";
    const PACKAGE: &'static str = "diagnostic_msgs";
    const MSG_TEXT: &'static str = ARRAY_MSG;
    const DEPS: &'static [(&'static str, &'static str)] = &[
        ("std_msgs/Header", STD_HEADER_MSG),
        ("builtin_interfaces/Time", TIME_MSG),
        ("diagnostic_msgs/DiagnosticStatus", STATUS_MSG),
        ("diagnostic_msgs/KeyValue", KEY_VALUE_MSG),
    ];
    fn set_stamp(&mut self, stamp: Time) {
        self.header.stamp = stamp;
    }
}
