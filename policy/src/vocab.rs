//! The vocabulary a model was trained with: `vocab.txt`, one word per line in id order, ids
//! 0 and 1 being `<pad>` and `<unk>` (the format `astra generate` writes beside a dataset).
//! Row `i` of the word table embeds word `i`, so the vocabulary is part of a checkpoint:
//! [`crate::checkpoint::save`] writes it with the weights, [`Vocabulary::read`] refuses a
//! checkpoint without one, and a warm start or a resumed run refuses a vocabulary other than
//! its checkpoint's.

use std::path::Path;

use crate::PolicyError;

/// The file name inside a checkpoint or dataset folder.
pub const FILE: &str = "vocab.txt";

/// The words of a vocabulary, in id order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Vocabulary {
    words: Vec<String>,
}

impl Vocabulary {
    /// Parses the text of a `vocab.txt` (`source` names it in errors, with the line): one
    /// word per line, the first two `<pad>` and `<unk>`, every other a normalised word (lower
    /// case letters, digits, `_` and `-`; the rule of `astra_scenarios::language`), no empty
    /// line and no word twice.
    pub fn from_text(text: &str, source: &str) -> Result<Self, PolicyError> {
        let bad = |line: usize, m: String| PolicyError::Data(format!("{source}: line {line}: {m}"));
        let lines: Vec<&str> = text.lines().map(str::trim).collect();
        for (i, special) in ["<pad>", "<unk>"].into_iter().enumerate() {
            if lines.get(i) != Some(&special) {
                return Err(bad(
                    i + 1,
                    format!("a vocabulary starts with <pad> and <unk>, expected `{special}`"),
                ));
            }
        }
        let mut seen = std::collections::HashMap::new();
        for (i, w) in lines.iter().enumerate().skip(2) {
            if w.is_empty() {
                return Err(bad(i + 1, "empty line".into()));
            }
            let normalised = w
                .chars()
                .all(|c| (c.is_alphanumeric() && !c.is_uppercase()) || c == '_' || c == '-');
            if !normalised {
                return Err(bad(
                    i + 1,
                    format!("`{w}` is not one normalised word (lower case, no punctuation)"),
                ));
            }
            if let Some(first) = seen.insert(*w, i + 1) {
                return Err(bad(i + 1, format!("`{w}` is listed twice (line {first})")));
            }
        }
        Ok(Self {
            words: lines.iter().map(|w| w.to_string()).collect(),
        })
    }

    /// `dir`'s `vocab.txt`; a folder without one is an error.
    pub fn read(dir: &Path) -> Result<Self, PolicyError> {
        let path = dir.join(FILE);
        let text = astra_fs::read_text(&path).map_err(|e| {
            PolicyError::Checkpoint(format!(
                "{}: {e} (a checkpoint carries the vocabulary it was trained with)",
                path.display()
            ))
        })?;
        Self::from_text(&text, &path.display().to_string())
    }

    /// The vocabulary of [`crate::data::synthetic`] trajectories: `<pad>`, `<unk>`, then
    /// `w2` … `w{n-1}`.
    pub fn synthetic(n: usize) -> Self {
        let mut words = vec!["<pad>".to_string(), "<unk>".to_string()];
        words.extend((2..n).map(|i| format!("w{i}")));
        Self { words }
    }

    /// The words, in id order.
    pub fn words(&self) -> &[String] {
        &self.words
    }

    /// How many words.
    pub fn len(&self) -> usize {
        self.words.len()
    }

    /// Never true: a vocabulary has at least `<pad>` and `<unk>`.
    pub fn is_empty(&self) -> bool {
        self.words.is_empty()
    }

    /// The `vocab.txt` text.
    pub fn text(&self) -> String {
        let mut s = self.words.join("\n");
        s.push('\n');
        s
    }

    /// An error unless `self` is `other` (`what` and `against` name the two in it): the first
    /// word that differs.
    pub fn expect_same(&self, other: &Self, what: &str, against: &str) -> Result<(), PolicyError> {
        if self == other {
            return Ok(());
        }
        let i = self
            .words
            .iter()
            .zip(&other.words)
            .position(|(a, b)| a != b)
            .unwrap_or(self.len().min(other.len()));
        Err(PolicyError::Checkpoint(format!(
            "{what}'s vocabulary ({} words) differs from {against}'s ({} words) at id {i}: {:?} vs {:?}",
            self.len(),
            other.len(),
            self.words.get(i),
            other.words.get(i)
        )))
    }
}
