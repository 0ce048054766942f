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

const POINT_MSG: &str =
    "# This contains the position of a point in free space\nfloat64 x\nfloat64 y\nfloat64 z\n";
const QUATERNION_MSG: &str = "# This represents an orientation in free space in quaternion form.\n\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";
const POSE_MSG: &str = "# A representation of pose in free space, composed of position and orientation.\n\nPoint position\nQuaternion orientation\n";
const MAP_META_MSG: &str = "# This hold basic information about the characteristics of the OccupancyGrid\n\n# The time at which the map was loaded\nbuiltin_interfaces/Time map_load_time\n\n# The map resolution [m/cell]\nfloat32 resolution\n\n# Map width [cells]\nuint32 width\n\n# Map height [cells]\nuint32 height\n\n# The origin of the map [m, m, rad].  This is the real-world pose of the\n# bottom left corner of cell (0,0) in the map.\ngeometry_msgs/Pose origin\n";
const OCCUPANCY_GRID_MSG: &str = "# This represents a 2-D grid map\nstd_msgs/Header header\n\n# MetaData for the map\nMapMetaData info\n\n# The map data, in row-major order, starting with (0,0).\n# Cell (1, 0) will be listed second, representing the next cell in the x direction.\n# Cell (0, 1) will be at the index equal to info.width, followed by (1, 1).\n# The values inside are application dependent, but frequently,\n# 0 represents unoccupied, 1 represents definitely occupied, and\n# -1 represents unknown.\nint8[] data\n";

cdr_struct!(
    /// `geometry_msgs/Point`.
    Point { x: f64, y: f64, z: f64 }
);

cdr_struct!(
    /// `geometry_msgs/Quaternion`.
    Quaternion { x: f64, y: f64, z: f64, w: f64 }
);

cdr_struct!(
    /// `geometry_msgs/Pose`.
    Pose { position: Point, orientation: Quaternion }
);

cdr_struct!(
    /// `nav_msgs/MapMetaData`.
    MapMetaData {
        map_load_time: Time,
        resolution: f32,
        width: u32,
        height: u32,
        origin: Pose,
    }
);

cdr_struct!(
    /// `nav_msgs/OccupancyGrid`: the gridworld (walls 100, free 0), an
    /// empowerment map or the visitation counts (free cells scaled 0–100),
    /// so RViz's and Foxglove's map panels draw them.
    OccupancyGrid { header: StdHeader, info: MapMetaData, data: Vec<i8> }
);

impl Message for OccupancyGrid {
    const NAME: &'static str = "OccupancyGrid";
    const PACKAGE: &'static str = "nav_msgs";
    const MSG_TEXT: &'static str = OCCUPANCY_GRID_MSG;
    const DEPS: &'static [(&'static str, &'static str)] = &[
        ("std_msgs/Header", STD_HEADER_MSG),
        ("builtin_interfaces/Time", TIME_MSG),
        ("nav_msgs/MapMetaData", MAP_META_MSG),
        ("geometry_msgs/Pose", POSE_MSG),
        ("geometry_msgs/Point", POINT_MSG),
        ("geometry_msgs/Quaternion", QUATERNION_MSG),
    ];
    fn set_stamp(&mut self, stamp: Time) {
        self.header.stamp = stamp.clone();
        self.info.map_load_time = stamp;
    }
}

impl OccupancyGrid {
    /// A grid of `rows × cols` cells, one metre each, frame `map`, from
    /// values in row-major order with row 0 at the top (as in a map file):
    /// ROS grids start at the bottom left, so rows are flipped.
    pub fn from_rows(rows: usize, cols: usize, top_down: &[i8]) -> OccupancyGrid {
        let mut data = Vec::with_capacity(rows * cols);
        for r in (0..rows).rev() {
            data.extend_from_slice(&top_down[r * cols..(r + 1) * cols]);
        }
        OccupancyGrid {
            header: StdHeader {
                frame_id: "map".into(),
                ..Default::default()
            },
            info: MapMetaData {
                resolution: 1.0,
                width: cols as u32,
                height: rows as u32,
                origin: Pose {
                    orientation: Quaternion {
                        w: 1.0,
                        ..Default::default()
                    },
                    ..Default::default()
                },
                ..Default::default()
            },
            data,
        }
    }
}

const LOG_MSG: &str = "##\n## Severity level constants\n##\n## These logging levels follow the Python Standard\n## https://docs.python.org/3/library/logging.html#logging-levels\n## And are implemented in rcutils as well\n## https://github.com/ros2/rcutils/blob/35f29850064e0c33a4063cbc947ebbfeada11dba/include/rcutils/logging.h#L164-L172\n## This leaves space for other standard logging levels to be inserted in the middle in the future,\n## as well as custom user defined levels.\n## Since there are several other logging enumeration standard for different implementations,\n## other logging implementations may need to provide level mappings to match their internal implementations.\n##\n\n# Debug is for pedantic information, which is useful when debugging issues.\nbyte DEBUG=10\n\n# Info is the standard informational level and is used to report expected\n# information.\nbyte INFO=20\n\n# Warning is for information that may potentially cause issues or possibly unexpected\n# behavior.\nbyte WARN=30\n\n# Error is for information that this node cannot resolve.\nbyte ERROR=40\n\n# Information about a impending node shutdown.\nbyte FATAL=50\n\n##\n## Fields\n##\n\n# Timestamp when this message was generated by the node.\nbuiltin_interfaces/Time stamp\n\n# Corresponding log level, see above definitions.\nuint8 level\n\n# The name representing the logger this message came from.\nstring name\n\n# The full log message.\nstring msg\n\n# The file the message came from.\nstring file\n\n# The function the message came from.\nstring function\n\n# The line in the file the message came from.\nuint32 line\n";

cdr_struct!(
    /// `rcl_interfaces/msg/Log`: a node's log line on `/rosout`.
    Log {
        stamp: Time,
        level: u8,
        name: String,
        msg: String,
        file: String,
        function: String,
        line: u32,
    }
);

impl Log {
    pub const DEBUG: u8 = 10;
    pub const INFO: u8 = 20;
    pub const WARN: u8 = 30;
    pub const ERROR: u8 = 40;
}

impl Message for Log {
    const NAME: &'static str = "Log";
    const PACKAGE: &'static str = "rcl_interfaces";
    const MSG_TEXT: &'static str = LOG_MSG;
    const DEPS: &'static [(&'static str, &'static str)] = &[("builtin_interfaces/Time", TIME_MSG)];
    fn set_stamp(&mut self, stamp: Time) {
        self.stamp = stamp;
    }
}
