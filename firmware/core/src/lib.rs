#![no_std]
//! Placeholder until issue 4 lands.
