//! The user node of the README (`examples/gain_node.rs`) and its unit test through the kind
//! test kit (`hil_runtime::testing`): the example's own source, compiled here so that its
//! `#[cfg(test)]` module runs with the suite (an example's tests would not).

#[allow(dead_code)]
#[path = "../examples/gain_node.rs"]
mod gain_node;
