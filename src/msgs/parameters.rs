//! `rcl_interfaces` parameter types and the requests and responses of the
//! six parameter services (`ros2 param list/get/describe/set`), field for
//! field as the stock `.msg` / `.srv` files; nested messages encode inline
//! (CDR has no per-struct header), so a result struct is its fields.

use super::{Cdr, CdrError, CdrReader, CdrWriter};
use serde::{Deserialize, Serialize};

/// `rcl_interfaces/msg/ParameterType`.
pub mod kind {
    pub const NOT_SET: u8 = 0;
    pub const BOOL: u8 = 1;
    pub const INTEGER: u8 = 2;
    pub const DOUBLE: u8 = 3;
    pub const STRING: u8 = 4;
    pub const BYTE_ARRAY: u8 = 5;
    pub const BOOL_ARRAY: u8 = 6;
    pub const INTEGER_ARRAY: u8 = 7;
    pub const DOUBLE_ARRAY: u8 = 8;
    pub const STRING_ARRAY: u8 = 9;
}

cdr_struct!(
    /// `rcl_interfaces/msg/ParameterValue` (`kind` is the `.msg`'s `type`).
    ParameterValue {
        kind: u8,
        bool_value: bool,
        integer_value: i64,
        double_value: f64,
        string_value: String,
        byte_array_value: Vec<u8>,
        bool_array_value: Vec<bool>,
        integer_array_value: Vec<i64>,
        double_array_value: Vec<f64>,
        string_array_value: Vec<String>,
    }
);

cdr_struct!(
    /// `rcl_interfaces/msg/Parameter`.
    Parameter { name: String, value: ParameterValue }
);

cdr_struct!(
    /// `rcl_interfaces/msg/FloatingPointRange`.
    FloatingPointRange { from_value: f64, to_value: f64, step: f64 }
);

cdr_struct!(
    /// `rcl_interfaces/msg/IntegerRange`.
    IntegerRange { from_value: i64, to_value: i64, step: u64 }
);

cdr_struct!(
    /// `rcl_interfaces/msg/ParameterDescriptor` (ranges: at most one each).
    ParameterDescriptor {
        name: String,
        kind: u8,
        description: String,
        additional_constraints: String,
        read_only: bool,
        dynamic_typing: bool,
        floating_point_range: Vec<FloatingPointRange>,
        integer_range: Vec<IntegerRange>,
    }
);

cdr_struct!(
    /// `rcl_interfaces/msg/SetParametersResult`.
    SetParametersResult { successful: bool, reason: String }
);

cdr_struct!(
    /// `rcl_interfaces/srv/ListParameters` request.
    ListParametersRequest { prefixes: Vec<String>, depth: u64 }
);

cdr_struct!(
    /// `rcl_interfaces/srv/ListParameters` response (its
    /// `ListParametersResult result`, inline).
    ListParametersResponse { names: Vec<String>, prefixes: Vec<String> }
);

cdr_struct!(
    /// The request of `get_parameters`, `get_parameter_types` and
    /// `describe_parameters`: the names asked about.
    NamesRequest { names: Vec<String> }
);

cdr_struct!(
    /// `rcl_interfaces/srv/GetParameters` response.
    GetParametersResponse { values: Vec<ParameterValue> }
);

cdr_struct!(
    /// `rcl_interfaces/srv/GetParameterTypes` response.
    GetParameterTypesResponse { types: Vec<u8> }
);

cdr_struct!(
    /// `rcl_interfaces/srv/DescribeParameters` response.
    DescribeParametersResponse { descriptors: Vec<ParameterDescriptor> }
);

cdr_struct!(
    /// The request of `set_parameters` and `set_parameters_atomically`.
    SetParametersRequest { parameters: Vec<Parameter> }
);

cdr_struct!(
    /// `rcl_interfaces/srv/SetParameters` response.
    SetParametersResponse { results: Vec<SetParametersResult> }
);

cdr_struct!(
    /// `rcl_interfaces/srv/SetParametersAtomically` response.
    SetParametersAtomicallyResponse { result: SetParametersResult }
);

/// Encodes `v` as a whole CDR message (encapsulation header first).
pub fn encode<T: Cdr>(v: &T) -> Vec<u8> {
    let mut w = CdrWriter::new();
    v.write(&mut w);
    w.into_bytes()
}

/// Decodes a whole CDR message of type `ty`.
pub fn decode<T: Cdr>(bytes: &[u8], ty: &'static str) -> Result<T, CdrError> {
    let mut r = CdrReader::new(bytes, ty)?;
    let v = T::read(&mut r)?;
    r.finish()?;
    Ok(v)
}
