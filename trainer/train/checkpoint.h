#pragma once
// The Ctrl-C checkpoint: a TrainState plus the identity of the run it belongs to (data
// fingerprint, model, loss, architecture, batch, learning rate, seed, threads), written atomically
// next to the model file (MODEL.json.ckpt). Resuming is refused, naming the differing setting, if
// the identity differs from the new run's (except the epoch limit, which may be raised), because
// a resumed run must continue bit for bit the run that was interrupted.
// Numbers are stored as JSON doubles (nlohmann writes the shortest text that reads back to the same
// double), RNG words as hex strings (they exceed JSON's signed integers).
#include <filesystem>
#include <string>

#include <nlohmann/json.hpp>

#include "train/trainer.h"

namespace racer {

inline constexpr const char* kCheckpointFormat = "racer-train-checkpoint";
inline constexpr int kCheckpointVersion = 1;

std::filesystem::path checkpoint_path(const std::filesystem::path& model_path);  // MODEL.json.ckpt

nlohmann::json checkpoint_to_json(const nlohmann::json& run, const TrainState& state);
void save_checkpoint(const std::filesystem::path& path, const nlohmann::json& run, const TrainState& state);

// Reads and validates a checkpoint for the run `run` (identity keys other than "max_epochs" must be
// equal) whose network has n_params weights. InputError naming the file and field otherwise.
TrainState load_checkpoint(const std::filesystem::path& path, const nlohmann::json& run, Eigen::Index n_params);
TrainState checkpoint_from_json(const nlohmann::json& doc, const std::string& source, const nlohmann::json& run,
                                Eigen::Index n_params);

nlohmann::json loss_terms_to_json(const LossTerms& t);
nlohmann::json history_to_json(const std::vector<EpochRecord>& history);

}  // namespace racer
