//! Parameters that take one of a few words: one declaration gives the
//! enum, its words as `templates/defaults.toml` and `--set` write them
//! (serde's names), the list the parameter rules offer (`NAMES`) and each
//! variant's word (`name`), so that the three cannot drift apart.
//!
//! ```
//! gut_mesh::choice! {
//!     /// How the serosa is built.
//!     pub enum Method { Auto = "auto", Offset = "offset" }
//! }
//! assert_eq!(Method::NAMES, &["auto", "offset"]);
//! assert_eq!(Method::Offset.name(), "offset");
//! ```

/// See the [module](crate::choice).
#[macro_export]
macro_rules! choice {
    (
        $(#[$meta:meta])*
        $vis:vis enum $name:ident {
            $($(#[$vmeta:meta])* $variant:ident = $word:literal),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
        $vis enum $name {
            $($(#[$vmeta])* #[serde(rename = $word)] $variant),+
        }
        impl $name {
            /// The words, in declaration order.
            pub const NAMES: &'static [&'static str] = &[$($word),+];
            /// Every variant, in declaration order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];
            /// This variant's word.
            pub fn name(self) -> &'static str {
                match self {
                    $($name::$variant => $word),+
                }
            }
        }
        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

#[cfg(test)]
mod tests {
    crate::choice! {
        /// A test choice.
        pub enum Shade { Light = "light", Dark = "dark" }
    }

    #[test]
    fn a_choice_reads_and_writes_its_words() {
        assert_eq!(Shade::NAMES, &["light", "dark"]);
        for (v, w) in Shade::ALL.iter().zip(Shade::NAMES) {
            assert_eq!(v.name(), *w);
            let read: Shade = serde_json::from_value(serde_json::json!(w)).unwrap();
            assert_eq!(read, *v);
            assert_eq!(serde_json::to_value(v).unwrap(), serde_json::json!(w));
        }
        assert!(serde_json::from_value::<Shade>(serde_json::json!("grey")).is_err());
    }
}
