//! Typed port schemas: a port carries a fixed list of named `f64` signals. A node kind
//! declares each port once as a `#[repr(C)]` struct of `f64` fields with [`signals!`]; the
//! struct's field names are the port's signal names in the graph, in the trace and on the
//! wire, and the node reads and writes whole structs through handles resolved at start-up
//! ([`crate::node::Input`], [`crate::node::Output`]): no name is looked up in a cycle.

use serde::{Deserialize, Serialize};

/// A port schema: named `f64` signals in frame order (SI units).
pub trait Signals: Copy + Default + 'static {
    /// Signal names, in frame order.
    const NAMES: &'static [&'static str];
    /// The unit of each signal (SI, e.g. `rad/s`; empty for a count or a flag).
    const UNITS: &'static [&'static str];
    /// The struct from frame values in the order of [`Signals::NAMES`] (missing ones 0).
    fn from_values(values: &[f64]) -> Self;
    /// Writes the fields into `out` in the order of [`Signals::NAMES`].
    fn to_values(&self, out: &mut [f64]);
}

/// Declares a port schema: a `#[repr(C)]` struct of `f64` fields that implements
/// [`Signals`], each field with its unit. Field doc comments say what each signal is.
///
/// ```
/// hil_runtime::signals! {
///     /// The command of a current-driven motor.
///     pub struct Current {
///         /// Current command.
///         i: "A",
///     }
/// }
/// use hil_runtime::signals::Signals;
/// assert_eq!(Current::NAMES, &["i"]);
/// assert_eq!(Current::UNITS, &["A"]);
/// ```
#[macro_export]
macro_rules! signals {
    ($(#[$meta:meta])* $vis:vis struct $name:ident { $($(#[$fmeta:meta])* $field:ident : $unit:literal),* $(,)? }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, Default, PartialEq)]
        #[repr(C)]
        $vis struct $name {
            $($(#[$fmeta])* pub $field: f64,)*
        }
        impl $crate::signals::Signals for $name {
            const NAMES: &'static [&'static str] = &[$(stringify!($field)),*];
            const UNITS: &'static [&'static str] = &[$($unit),*];
            fn from_values(values: &[f64]) -> Self {
                let mut it = values.iter().copied();
                $name { $($field: it.next().unwrap_or(0.0),)* }
            }
            fn to_values(&self, out: &mut [f64]) {
                let values = [$(self.$field),*];
                out[..values.len()].copy_from_slice(&values);
            }
        }
    };
}

/// One declared port: name, signal names, and for outputs whether it is sampled at the
/// cycle start (drivers) rather than computed from the inputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PortSpec {
    /// Port name.
    pub name: String,
    /// Signal names, in frame order.
    pub signals: Vec<String>,
    /// Unit of each signal (empty when unknown, or for a count or a flag).
    pub units: Vec<String>,
    /// Output published at the cycle start, before inputs are awaited (drivers).
    pub sampled: bool,
}

/// The ports a node kind declares, built with [`Ports::input`] and [`Ports::output`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Ports {
    /// Input ports.
    pub inputs: Vec<PortSpec>,
    /// Output ports.
    pub outputs: Vec<PortSpec>,
}

impl Ports {
    /// No ports yet.
    pub fn new() -> Ports {
        Ports::default()
    }

    /// Adds an input port of schema `S`.
    pub fn input<S: Signals>(mut self, name: &str) -> Ports {
        self.inputs.push(PortSpec::of::<S>(name, false));
        self
    }

    /// Adds an output port of schema `S`, computed from the inputs.
    pub fn output<S: Signals>(mut self, name: &str) -> Ports {
        self.outputs.push(PortSpec::of::<S>(name, false));
        self
    }

    /// Adds an output port of schema `S`, sampled at the cycle start (drivers).
    pub fn sampled<S: Signals>(mut self, name: &str) -> Ports {
        self.outputs.push(PortSpec::of::<S>(name, true));
        self
    }

    /// Adds an input port whose signals are known only at run time (user nodes).
    pub fn input_named(mut self, name: &str, signals: Vec<String>) -> Ports {
        self.inputs.push(PortSpec::named(name, signals, false));
        self
    }

    /// Adds an output port whose signals are known only at run time (user nodes).
    pub fn output_named(mut self, name: &str, signals: Vec<String>, sampled: bool) -> Ports {
        self.outputs.push(PortSpec::named(name, signals, sampled));
        self
    }
}

impl PortSpec {
    /// A port of schema `S`.
    pub fn of<S: Signals>(name: &str, sampled: bool) -> PortSpec {
        PortSpec {
            name: name.to_string(),
            signals: S::NAMES.iter().map(|s| s.to_string()).collect(),
            units: S::UNITS.iter().map(|s| s.to_string()).collect(),
            sampled,
        }
    }

    /// A port with signals known only at run time (units unknown).
    pub fn named(name: &str, signals: Vec<String>, sampled: bool) -> PortSpec {
        PortSpec {
            name: name.to_string(),
            units: vec![String::new(); signals.len()],
            signals,
            sampled,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    crate::signals! {
        /// A test schema.
        struct Two {
            /// First.
            a: "m",
            /// Second.
            b: "s",
        }
    }

    #[test]
    fn a_schema_round_trips_through_values() {
        assert_eq!(Two::NAMES, &["a", "b"]);
        assert_eq!(Two::UNITS, &["m", "s"]);
        let v = Two { a: 1.5, b: -2.0 };
        let mut out = [0.0; 4];
        v.to_values(&mut out);
        assert_eq!(out, [1.5, -2.0, 0.0, 0.0]);
        assert_eq!(Two::from_values(&out), v);
        assert_eq!(Two::from_values(&[3.0]), Two { a: 3.0, b: 0.0 });
        let p = Ports::new().input::<Two>("in").sampled::<Two>("out");
        assert_eq!(p.inputs[0].signals, vec!["a", "b"]);
        assert!(p.outputs[0].sampled);
    }
}
