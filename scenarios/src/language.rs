//! Prompts and their tokens: templates with paraphrases, and a word-level tokenizer with a
//! vocabulary file and an unknown-word token.
//!
//! Text is normalised before it is split: lower case, and every character that is not a
//! letter, digit, `_` or `-` separates words ("Pick the red apple, and place it!" gives
//! `pick the red apple and place it`). Ids 0 and 1 are `<pad>` and `<unk>`; the vocabulary file
//! lists one word per line in id order, starting with those two.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The padding token's id.
pub const PAD: u32 = 0;
/// The unknown-word token's id.
pub const UNK: u32 = 1;
const SPECIAL: [&str; 2] = ["<pad>", "<unk>"];

/// The prompt templates: `{target}` and `{container}` are replaced by their descriptions
/// (`red apple`, `small green cube`, `blue bin`). Template 0 is the canonical one; the others
/// are paraphrases.
pub const TEMPLATES: &[&str] = &[
    "pick the {target} and place it into the {container}",
    "put the {target} in the {container}",
    "move the {target} into the {container}",
    "place the {target} inside the {container}",
    "grab the {target} and drop it in the {container}",
    "pick up the {target} and put it into the {container}",
];

/// Fills template `template` (an index into [`TEMPLATES`], taken modulo their number).
///
/// ```
/// let p = astra_scenarios::language::prompt(0, "red apple", "blue bin");
/// assert_eq!(p, "pick the red apple and place it into the blue bin");
/// ```
pub fn prompt(template: usize, target: &str, container: &str) -> String {
    TEMPLATES[template % TEMPLATES.len()]
        .replace("{target}", target)
        .replace("{container}", container)
}

/// The vocabulary of everything a suite over `catalogue` can say: the templates, every
/// palette colour, the size words and every object and container name. `scenarios/vocab.txt`
/// is this for the built-in catalogue (a test keeps it so).
pub fn vocabulary(catalogue: &crate::Catalogue) -> Tokenizer {
    let mut texts: Vec<String> = TEMPLATES
        .iter()
        .map(|t| t.replace("{target}", " ").replace("{container}", " "))
        .collect();
    texts.extend(
        astra_control::scene::PALETTE
            .iter()
            .map(|(n, _)| n.to_string()),
    );
    texts.extend(["small".to_string(), "large".to_string()]);
    texts.extend(catalogue.objects.iter().map(|o| o.name.replace('_', " ")));
    texts.extend(
        catalogue
            .containers
            .iter()
            .map(|c| c.name.replace('_', " ")),
    );
    Tokenizer::from_texts(texts.iter().map(String::as_str))
}

/// Splits normalised text into words.
pub fn words(text: &str) -> Vec<String> {
    text.to_lowercase()
        .split(|c: char| !(c.is_alphanumeric() || c == '_' || c == '-'))
        .filter(|w| !w.is_empty())
        .map(str::to_string)
        .collect()
}

/// A vocabulary-file problem.
#[derive(Debug, thiserror::Error)]
pub enum VocabError {
    /// The file could not be read or written.
    #[error("vocabulary {path}: {reason}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        reason: std::io::Error,
    },
    /// The file's contents are wrong.
    #[error("vocabulary {path}: line {line}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

/// A word-level tokenizer.
#[derive(Debug, Clone, PartialEq)]
pub struct Tokenizer {
    words: Vec<String>,
    ids: HashMap<String, u32>,
}

impl Tokenizer {
    /// A tokenizer over the given words (after `<pad>` and `<unk>`), sorted and deduplicated so
    /// the same words give the same ids.
    ///
    /// ```
    /// use astra_scenarios::language::{Tokenizer, UNK};
    /// let tok = Tokenizer::from_texts(["pick the red apple", "place it"]);
    /// let ids = tok.encode("Pick the RED apple, now!");
    /// assert_eq!(ids[3], tok.id("apple").unwrap());
    /// assert_eq!(ids[4], UNK);
    /// assert_eq!(tok.decode(&ids[..4]), "pick the red apple");
    /// ```
    pub fn from_texts<'a>(texts: impl IntoIterator<Item = &'a str>) -> Self {
        let mut all: Vec<String> = texts.into_iter().flat_map(words).collect();
        all.sort();
        all.dedup();
        Self::from_list(all.into_iter().filter(|w| !SPECIAL.contains(&w.as_str())))
    }

    fn from_list(list: impl Iterator<Item = String>) -> Self {
        let mut words: Vec<String> = SPECIAL.iter().map(|s| s.to_string()).collect();
        words.extend(list);
        let ids = words
            .iter()
            .enumerate()
            .map(|(i, w)| (w.clone(), i as u32))
            .collect();
        Self { words, ids }
    }

    /// The words, in id order (`<pad>` and `<unk>` first).
    pub fn words(&self) -> &[String] {
        &self.words
    }

    /// Reads a vocabulary file (one word per line, `<pad>` and `<unk>` first).
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, VocabError> {
        let path = path.as_ref();
        let text = astra_fs::read_text(path).map_err(|reason| VocabError::Io {
            path: path.to_path_buf(),
            reason,
        })?;
        Self::from_text(&text, path)
    }

    /// Parses the text of a vocabulary file (`path` names it in errors; the file format of
    /// [`Self::from_file`]), e.g. one built into the binary.
    pub fn from_text(text: &str, path: impl AsRef<Path>) -> Result<Self, VocabError> {
        let path = path.as_ref();
        let invalid = |line: usize, message: String| VocabError::Invalid {
            path: path.to_path_buf(),
            line,
            message,
        };
        let lines: Vec<&str> = text.lines().collect();
        for (i, s) in SPECIAL.iter().enumerate() {
            if lines.get(i).map(|l| l.trim()) != Some(*s) {
                return Err(invalid(i + 1, format!("expected `{s}`")));
            }
        }
        let mut seen = HashMap::new();
        let mut list = Vec::new();
        for (i, line) in lines.iter().enumerate().skip(SPECIAL.len()) {
            let w = line.trim();
            if w.is_empty() {
                return Err(invalid(i + 1, "empty line".into()));
            }
            if words(w) != [w.to_string()] {
                return Err(invalid(
                    i + 1,
                    format!("`{w}` is not one normalised word (lower case, no punctuation)"),
                ));
            }
            if let Some(first) = seen.insert(w.to_string(), i + 1) {
                return Err(invalid(i + 1, format!("`{w}` repeats line {first}")));
            }
            list.push(w.to_string());
        }
        Ok(Self::from_list(list.into_iter()))
    }

    /// Writes the vocabulary file (to a temporary file, then renamed into place).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), VocabError> {
        let path = path.as_ref();
        let io = |reason| VocabError::Io {
            path: path.to_path_buf(),
            reason,
        };
        let mut text = self.words.join("\n");
        text.push('\n');
        astra_fs::write_atomic(path, text.as_bytes()).map_err(io)
    }

    /// Number of tokens, `<pad>` and `<unk>` included.
    pub fn len(&self) -> usize {
        self.words.len()
    }

    /// Whether only the special tokens are there.
    pub fn is_empty(&self) -> bool {
        self.words.len() == SPECIAL.len()
    }

    /// The id of a (normalised) word.
    pub fn id(&self, word: &str) -> Option<u32> {
        self.ids.get(word).copied()
    }

    /// The ids of a text's words, [`UNK`] for words not in the vocabulary.
    pub fn encode(&self, text: &str) -> Vec<u32> {
        words(text)
            .iter()
            .map(|w| self.id(w).unwrap_or(UNK))
            .collect()
    }

    /// The words of ids, space-separated (`<unk>` for unknown ids).
    pub fn decode(&self, ids: &[u32]) -> String {
        ids.iter()
            .map(|&i| {
                self.words
                    .get(i as usize)
                    .map_or(SPECIAL[1], String::as_str)
            })
            .collect::<Vec<_>>()
            .join(" ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vocabulary_files_round_trip_and_bad_files_name_the_line() {
        let dir = std::env::temp_dir().join(format!("astra-vocab-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let tok = Tokenizer::from_texts(TEMPLATES.iter().copied());
        let path = dir.join("vocab.txt");
        tok.save(&path).unwrap();
        assert_eq!(Tokenizer::from_file(&path).unwrap(), tok);
        for (text, needle) in [
            ("<unk>\n<pad>\n", "line 1: expected `<pad>`"),
            (
                "<pad>\n<unk>\napple\napple\n",
                "line 4: `apple` repeats line 3",
            ),
            (
                "<pad>\n<unk>\nRed apple\n",
                "line 3: `Red apple` is not one normalised word",
            ),
            ("<pad>\n<unk>\n\n", "line 3: empty line"),
        ] {
            std::fs::write(&path, text).unwrap();
            let e = Tokenizer::from_file(&path).unwrap_err().to_string();
            assert!(e.contains(needle), "{e}");
        }
        assert!(Tokenizer::from_file(dir.join("none.txt")).is_err());
    }

    #[test]
    fn every_template_names_both_slots() {
        for t in TEMPLATES {
            assert!(t.contains("{target}") && t.contains("{container}"), "{t}");
        }
        assert_eq!(
            words("Pick, the RED-ish apple!"),
            ["pick", "the", "red-ish", "apple"]
        );
    }
}
