// SequenceSet: the sequences an exact scan runs over, stored contiguously in
// blocks (one per set, plus the blocks it shares with the sets it was derived
// from through add_shared).
//
// Thread-safety: const methods may be called from many threads; add() and
// checked_add() need exclusive access. Views returned by view() and
// references from summary() stay valid until the next add.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "engine/distance/distance.h"

namespace mocapdb::distance {

class SequenceSet {
 public:
  explicit SequenceSet(uint32_t dims);
  // A copy shares every block with the original (they are immutable once
  // written) and appends to a block of its own.
  SequenceSet(const SequenceSet& other);
  SequenceSet& operator=(const SequenceSet& other);
  SequenceSet(SequenceSet&&) noexcept = default;
  SequenceSet& operator=(SequenceSet&&) noexcept = default;

  // Appends a copy of seq with its summary (summarize(seq, params)).
  // REQUIRES: checked_add would succeed (asserted in debug builds). Ids
  // should be unique: scans break distance ties by id.
  void add(uint64_t id, SeqView seq, SeqSummary summary);
  // As add(), but returns InvalidArgument (naming the id) instead of adding
  // when seq fails check_sequence, has the wrong dims, or the summary's
  // array sizes do not match the sequence (e.g. decoded from damaged bytes).
  Status checked_add(uint64_t id, SeqView seq, SeqSummary summary);
  // Appends sequence i of `from` (same id, frames and summary) without
  // copying them: both sets then share the immutable block and summary, and
  // `from` may be destroyed first. Costs O(1), which is what lets a newer
  // snapshot's search state be derived from the cached one cheaply.
  // REQUIRES: from.dims() == dims(), i < from.size().
  void add_shared(const SequenceSet& from, size_t i);
  void reserve(size_t sequences, size_t total_frames);

  uint32_t dims() const { return dims_; }
  size_t size() const { return ids_.size(); }
  size_t block_count() const { return blocks_.size(); }
  SeqView view(size_t i) const {
    return SeqView{blocks_[where_[i].block]->data() + where_[i].offset, frames_[i], dims_};
  }
  uint64_t id(size_t i) const { return ids_[i]; }
  const SeqSummary& summary(size_t i) const { return *summaries_[i]; }
  // Prefetch stages for a candidate visited out of order, each issued a few
  // candidates before the next, so that every load finds its address cached:
  // (1) the bookkeeping (block and offset, length, summary pointer);
  void prefetch_entry(size_t i) const {
    __builtin_prefetch(&where_[i]);
    __builtin_prefetch(&frames_[i]);
    __builtin_prefetch(&summaries_[i]);
  }
  // (2) the summary header and the first and last frames (what LB_Kim reads);
  // then Cascade::prefetch for the envelope.
  void prefetch_frames(size_t i) const {
    __builtin_prefetch(summaries_[i].get());
    const SeqView v = view(i);
    __builtin_prefetch(v.data);
    __builtin_prefetch(v.data + static_cast<size_t>(v.frames) * v.dims - 1);
  }

 private:
  struct Where {
    uint32_t block;  // index into blocks_
    size_t offset;   // first float of the sequence in that block
  };
  // Frames of many sequences back to back, row-major. Only the block this
  // set appends to (own_) is ever written, and never once another set
  // references it (start_own_block_if_shared).
  using Block = std::vector<float>;
  uint32_t dims_;
  std::vector<std::shared_ptr<const Block>> blocks_;
  std::shared_ptr<Block> own_;  // == blocks_[own_index_] once created
  uint32_t own_index_ = 0;
  std::vector<Where> where_;
  std::vector<uint32_t> frames_;
  std::vector<uint64_t> ids_;
  std::vector<std::shared_ptr<const SeqSummary>> summaries_;
  void start_own_block_if_shared();
  // add_shared's map from the source set's block indices to ours (a hint:
  // each entry is checked against the block it names).
  const SequenceSet* remap_from_ = nullptr;
  std::vector<uint32_t> remap_;
};

}  // namespace mocapdb::distance
