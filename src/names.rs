//! Enums that requests and stored records spell by name (methods, weights,
//! target forms) get their names from one table each, written with [`named`].

/// Implement the one table of names of an enum spelled by name: `ALL`,
/// `name`, `from_name`, `names` (for messages), and the conversions serde
/// uses with `#[serde(into = "&'static str", try_from = "String")]`.
macro_rules! named {
    ($t:ident { $($v:ident => $n:literal),+ $(,)? }) => {
        impl $t {
            /// Every value, in the order of its documentation.
            pub const ALL: &'static [$t] = &[$($t::$v),+];

            /// The name requests and records use.
            pub fn name(self) -> &'static str {
                match self {
                    $($t::$v => $n),+
                }
            }

            /// The value called `name`, if any.
            pub fn from_name(name: &str) -> Option<$t> {
                Self::ALL.iter().copied().find(|v| v.name() == name)
            }

            /// The names, for messages: `"a", "b" or "c"`.
            pub fn names() -> String {
                let all: Vec<String> = Self::ALL.iter().map(|v| format!("{:?}", v.name())).collect();
                match all.split_last() {
                    Some((last, [])) => last.clone(),
                    Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
                    None => String::new(),
                }
            }
        }

        impl From<$t> for &'static str {
            fn from(v: $t) -> &'static str {
                v.name()
            }
        }

        impl TryFrom<String> for $t {
            type Error = String;

            fn try_from(s: String) -> Result<$t, String> {
                $t::from_name(&s).ok_or_else(|| format!("unknown {}: {s:?}", stringify!($t)))
            }
        }
    };
}

pub(crate) use named;
