//! Request bodies as both kinds of request read them: [`json`] decodes the
//! bytes into a tree and walks it against a schema (objects where it has
//! objects, only its keys, each once), so every error speaks the schema's
//! terms; [`shared`] holds the parts plans and sessions have in common.

pub mod json;
pub mod shared;
