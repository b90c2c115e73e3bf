#include "hbrb/server/job_manager.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <system_error>

#include "hbrb/rpc/convert.h"
#include "hbrb/server/trainer.h"
#include "hbrb/util/error.h"

namespace hbrb::server {

JobManager::JobManager(TrainerFunction trainer, JobManagerOptions options)
    : trainer_(std::move(trainer)), options_(options), worker_([this] { WorkerLoop(); }) {}

JobManager::~JobManager() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
    for (auto& [id, job] : jobs_) job->cancel_requested = true;
  }
  work_ready_.notify_all();
  worker_.join();
}

void JobManager::Reserve(std::size_t bytes) {
  std::lock_guard lock(mutex_);
  if (reserved_bytes_ + bytes > options_.memory_limit_bytes) {
    throw Error(ErrorCode::kResourceExhausted,
                "training memory limit of " + std::to_string(options_.memory_limit_bytes >> 20) +
                    " MiB reached (raise --train-memory-mb or wait for running jobs)");
  }
  reserved_bytes_ += bytes;
}

void JobManager::Release(std::size_t bytes) {
  std::lock_guard lock(mutex_);
  reserved_bytes_ -= std::min(bytes, reserved_bytes_);
}

std::size_t JobManager::reserved_bytes() const {
  std::lock_guard lock(mutex_);
  return reserved_bytes_;
}

void JobManager::CheckQueueSpace() const {
  std::lock_guard lock(mutex_);
  if (queue_.size() >= options_.max_queued_jobs) {
    throw Error(ErrorCode::kResourceExhausted, "training queue is full (" +
                                                   std::to_string(queue_.size()) +
                                                   " jobs waiting); try again later");
  }
}

std::string JobManager::Submit(TrainingSet data, const TrainingJobOptions& options,
                               std::optional<std::size_t> memory) {
  // The trainer's own check, before anything is queued.
  ToTrainOptions(options, 1).Check();
  std::string id;
  std::uint64_t images = 0;
  std::uint64_t descriptors = 0;
  {
    std::lock_guard lock(mutex_);
    if (queue_.size() >= options_.max_queued_jobs) {
      throw Error(ErrorCode::kResourceExhausted, "training queue is full (" +
                                                     std::to_string(queue_.size()) +
                                                     " jobs waiting); try again later");
    }
    id = "job-" + std::to_string(next_job_++);
    auto job = std::make_unique<Job>();
    images = data.num_images();
    descriptors = data.descriptors.size() / 32;
    job->status.id = id;
    job->status.state = JobState::kQueued;
    job->status.stage = "queued";
    job->status.images = data.num_images();
    job->status.descriptors = data.descriptors.size() / 32;
    job->status.options = options;
    job->memory = memory.value_or(data.descriptors.size());
    job->data = std::move(data);
    jobs_.emplace(id, std::move(job));
    order_.push_back(id);
    queue_.push_back(id);
    ForgetOldLocked();
  }
  work_ready_.notify_one();
  spdlog::info("training {} queued: {} images, {} descriptors, k={} L={}", id, images, descriptors,
               options.k, options.L);
  return id;
}

void JobManager::Discard(const std::string& id) {
  std::lock_guard lock(mutex_);
  auto it = jobs_.find(id);
  if (it == jobs_.end()) return;
  Job& job = *it->second;
  job.cancel_requested = true;
  if (job.status.state == JobState::kRunning) {
    // The worker owns it until the trainer returns; it drops the job then.
    job.status.id.clear();
    return;
  }
  reserved_bytes_ -= std::min(job.memory, reserved_bytes_);
  job.memory = 0;
  queue_.erase(std::remove(queue_.begin(), queue_.end(), id), queue_.end());
  order_.erase(std::remove(order_.begin(), order_.end(), id), order_.end());
  jobs_.erase(it);
}

JobManager::Job& JobManager::FindLocked(const std::string& id) const {
  auto it = jobs_.find(id);
  if (it == jobs_.end() || it->second->status.id.empty()) {
    throw Error(ErrorCode::kNotFound,
                "training job '" + proto::Abbreviate(id) + "' does not exist");
  }
  return *it->second;
}

TrainingJob JobManager::Status(const std::string& id) const {
  std::lock_guard lock(mutex_);
  return FindLocked(id).status;
}

std::vector<TrainingJob> JobManager::List() const {
  std::lock_guard lock(mutex_);
  std::vector<TrainingJob> result;
  for (const std::string& id : order_) {
    const Job& job = *jobs_.at(id);
    if (!job.status.id.empty()) result.push_back(job.status);
  }
  return result;
}

TrainingJob JobManager::Cancel(const std::string& id) {
  std::lock_guard lock(mutex_);
  Job& job = FindLocked(id);
  if (IsFinal(job.status.state)) return job.status;
  job.cancel_requested = true;
  if (job.status.state == JobState::kQueued) {
    queue_.erase(std::remove(queue_.begin(), queue_.end(), id), queue_.end());
    reserved_bytes_ -= std::min(job.memory, reserved_bytes_);
    job.memory = 0;
    job.data = TrainingSet{};
    job.status.state = JobState::kCancelled;
    job.status.stage = "cancelled";
    ++ended_[JobState::kCancelled];
    spdlog::info("training {} cancelled while queued", id);
    NotifyLocked(job);
  } else {
    spdlog::info("training {}: cancel requested (running, stops at its next check)", id);
  }
  return job.status;
}

VocabularyPtr JobManager::Result(const std::string& id) const {
  std::lock_guard lock(mutex_);
  const Job& job = FindLocked(id);
  if (job.status.state == JobState::kSucceeded && job.result == nullptr) {
    throw Error(ErrorCode::kFailedPrecondition,
                "training job '" + id + "': its vocabulary was dropped (the server keeps the " +
                    std::to_string(options_.max_kept_results) +
                    " newest results and the active one)");
  }
  if (job.status.state != JobState::kSucceeded) {
    throw Error(ErrorCode::kFailedPrecondition, "training job '" + id +
                                                    "' has no vocabulary (state " +
                                                    proto::JobStateName(job.status.state) + ")");
  }
  return job.result;
}

void JobManager::SetActive(const std::string& id) {
  std::lock_guard lock(mutex_);
  for (auto& [job_id, job] : jobs_) {
    const bool active = job_id == id;
    if (job->status.active != active) {
      job->status.active = active;
      NotifyLocked(*job);
    }
  }
}

std::uint64_t JobManager::Subscribe(const std::string& id, Listener listener) {
  std::lock_guard lock(mutex_);
  const Job& job = FindLocked(id);
  const std::uint64_t subscription = next_subscription_++;
  listener(job.status);
  listeners_.emplace(subscription, std::make_pair(id, std::move(listener)));
  return subscription;
}

void JobManager::Unsubscribe(std::uint64_t subscription) {
  std::lock_guard lock(mutex_);
  listeners_.erase(subscription);
}

void JobManager::NotifyLocked(const Job& job) {
  for (auto& [subscription, entry] : listeners_) {
    if (entry.first == job.status.id) entry.second(job.status);
  }
}

void JobManager::ForgetOldLocked() {
  // Results (whole vocabularies) are kept for the newest max_kept_results
  // succeeded jobs and the active one; older ones keep their status only.
  std::size_t results = 0;
  for (auto it = order_.rbegin(); it != order_.rend(); ++it) {
    Job& job = *jobs_.at(*it);
    if (job.result == nullptr || job.status.active) continue;
    if (++results > options_.max_kept_results) {
      job.result.reset();
      job.status.message = "vocabulary dropped: the server keeps the newest " +
                           std::to_string(options_.max_kept_results) + " results";
    }
  }
  std::size_t finished = 0;
  for (const std::string& id : order_) finished += IsFinal(jobs_.at(id)->status.state);
  for (auto it = order_.begin(); finished > options_.max_kept_jobs && it != order_.end();) {
    Job& job = *jobs_.at(*it);
    if (IsFinal(job.status.state) && !job.status.active) {
      jobs_.erase(*it);
      it = order_.erase(it);
      --finished;
    } else {
      ++it;
    }
  }
}

void JobManager::WorkerLoop() {
  std::unique_lock lock(mutex_);
  while (true) {
    work_ready_.wait(lock, [this] { return stopping_ || !queue_.empty(); });
    if (stopping_) return;
    const std::string id = queue_.front();
    queue_.pop_front();
    Job* job = jobs_.at(id).get();
    job->status.state = JobState::kRunning;
    job->status.stage = "starting";
    NotifyLocked(*job);
    spdlog::info("training {} started", id);
    lock.unlock();

    VocabularyPtr result;
    std::string failure;
    bool cancelled = false;
    auto progress = [this, job](double fraction, const std::string& stage) {
      std::lock_guard progress_lock(mutex_);
      job->status.progress = std::clamp(fraction, 0.0, 1.0);
      job->status.stage = stage;
      NotifyLocked(*job);
    };
    auto is_cancelled = [this, job] {
      std::lock_guard cancel_lock(mutex_);
      return job->cancel_requested;
    };
    try {
      if (!trainer_) throw Error(ErrorCode::kUnsupported, "this server has no trainer");
      TrainingSet data = std::move(job->data);
      job->data = TrainingSet{};
      result = trainer_(std::move(data), job->status.options, progress, is_cancelled);
      if (is_cancelled()) cancelled = true;
    } catch (const Error& e) {
      cancelled = e.code() == ErrorCode::kCancelled || is_cancelled();
      failure = e.what();
    } catch (const std::bad_alloc&) {
      failure = "out of memory while training";
    } catch (const std::system_error& e) {
      // std::thread could not start a thread (EAGAIN: a process or memory limit).
      failure = std::string("could not start the training threads (") + e.what() +
                "); ask for fewer threads or retry later";
    } catch (const std::exception& e) {
      failure = std::string("internal error: ") + e.what();
    }

    lock.lock();
    reserved_bytes_ -= std::min(job->memory, reserved_bytes_);
    job->memory = 0;
    job->data = TrainingSet{};
    if (job->status.id.empty()) {  // Discarded while running.
      order_.erase(std::remove(order_.begin(), order_.end(), id), order_.end());
      jobs_.erase(id);
      continue;
    }
    if (cancelled) {
      job->status.state = JobState::kCancelled;
      job->status.stage = "cancelled";
      spdlog::info("training {} cancelled", id);
    } else if (!failure.empty() || result == nullptr) {
      job->status.state = JobState::kFailed;
      job->status.stage = "failed";
      job->status.message = failure.empty() ? "trainer returned no vocabulary" : failure;
      spdlog::warn("training {} failed: {}", id, job->status.message);
    } else {
      job->result = result;
      job->status.state = JobState::kSucceeded;
      job->status.stage = "done";
      job->status.progress = 1.0;
      job->status.vocabulary_checksum = result->checksum();
      job->status.num_words = result->num_words();
      spdlog::info("training {} done: {} words, checksum {:08x}", id, result->num_words(),
                   result->checksum());
    }
    ++ended_[job->status.state];
    NotifyLocked(*job);
    ForgetOldLocked();
  }
}

std::uint64_t JobManager::ended(JobState state) const {
  std::lock_guard lock(mutex_);
  const auto found = ended_.find(state);
  return found == ended_.end() ? 0 : found->second;
}

}  // namespace hbrb::server
