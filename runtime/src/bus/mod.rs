//! The bus: CANopen (CiA 301/402) frames and object-dictionary names
//! ([`canopen`]), the EPOS's start-up and state machine ([`drive`]), the
//! sensor frames of `schemas/sensors.dbc` ([`sensors`]), one leg's frames
//! in and out ([`leg`]) and the identifier rules of a configuration ([`ids`]).
//! No I/O: frames go in and out as [`canopen::RawFrame`].

pub mod canopen;
pub mod drive;
pub mod ids;
pub mod leg;
pub mod sensors;

pub use ids::BusGains;
