//! # astra-scenarios
//!
//! The tasks Astra-MPC is judged on: an object catalogue of everyday-object stand-ins
//! ([`catalogue`]), prompts and a word-level tokenizer ([`language`]) and the discrete
//! keypose action space the policy acts in ([`action`]).
//!
//! ```
//! use astra_scenarios::{catalogue::Size, Catalogue};
//! let catalogue = Catalogue::builtin();
//! let apple = catalogue.object("apple").unwrap();
//! let body = apple.body("red_apple", "red", Size::Small, [0.5, 0.1, 0.027], 0.0)?;
//! assert!((body.mass.unwrap() - 0.15 * 0.75f64.powi(3)).abs() < 1e-12);
//! assert!(apple.grasp_width(Size::Regular).unwrap() < 0.075);
//! # Ok::<(), String>(())
//! ```

pub mod action;
pub mod catalogue;
pub mod dataset;
pub mod episode;
pub mod eval;
pub mod executor;
pub mod expert;
pub mod gallery;
pub mod language;
#[cfg(feature = "policy")]
pub mod learned;
pub mod report;
pub mod results;
pub mod sample;
pub mod suite;

pub use action::{ACTION_DIMS, ACTION_NAMES, ActionError, ActionSpace, Bins, Gripper, Keypose};
pub use catalogue::{Catalogue, CatalogueError};
pub use language::Tokenizer;
pub use suite::{CollisionModel, ResolveError, Split, Suite, Task};
