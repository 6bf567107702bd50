// Recipes: the store's versioned recipes, read strictly by the
// controller's recipe module (docs/recipes.md) before anything is stored.
#include "api/convert.hpp"
#include "api/services.hpp"
#include "json/json_fields.hpp"
#include "pmd/protocol/api.hpp"
#include "pmd/v1/recipes.grpc.pb.h"

namespace pmd::api {
namespace {

using controller::Fault;
using controller::fault;

// The recipe in `text`, or the fault 401 naming the JSON path.
Expected<controller::Recipe> read_recipe(const std::string& text, controller::FaultError* why) {
  if (text.size() > protocol::kMaxRecipeBytes) {
    *why = fault(Fault::kRecipeInvalid, invalid("json", "is " + std::to_string(text.size()) + " bytes, at most " +
                                                            std::to_string(protocol::kMaxRecipeBytes)));
    return why->error;
  }
  auto doc = jf::parse_json_text(text, "recipe");
  if (!doc.ok()) {
    *why = fault(Fault::kRecipeInvalid, doc.error());
    return doc.error();
  }
  auto r = controller::recipe_from_json(*doc);
  if (!r.ok()) *why = fault(Fault::kRecipeInvalid, r.error());
  return r;
}

class RecipesService final : public v1::Recipes::Service {
 public:
  explicit RecipesService(Shared& s) : s_(s) {}

  grpc::Status List(grpc::ServerContext* ctx, const v1::ListRecipesRequest*, v1::ListRecipesResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Recipes::service_full_name(), "List", &caller); !st.ok()) return st;
    auto all = store().list_recipes();
    if (!all.ok()) return status(all.error());
    for (const auto& v : *all) {
      auto* r = out->add_recipes();
      r->set_name(v.name);
      r->set_version(static_cast<std::uint32_t>(v.version));
      r->set_created_unix_ms(v.created_unix_ms);
      controller::FaultError why;
      if (auto rec = read_recipe(v.json_text, &why); rec.ok()) {
        r->set_description(rec->description);
        r->set_kind(to_proto(rec->kind));
        r->set_wafer_diameter_mm(rec->wafer_diameter_mm);
      }
    }
    return grpc::Status::OK;
  }

  grpc::Status Get(grpc::ServerContext* ctx, const v1::GetRecipeRequest* req, v1::GetRecipeResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Recipes::service_full_name(), "Get", &caller); !st.ok()) return st;
    if (req->name().empty()) return api_error(grpc::StatusCode::INVALID_ARGUMENT, "name", "is required");
    std::optional<int> version;
    if (req->has_version()) version = static_cast<int>(req->version());
    auto v = store().get_recipe(req->name(), version);
    if (!v.ok()) {
      if (v.error().code == ErrorCode::kNotFound) return status(fault(Fault::kRecipeNotFound, v.error()));
      return status(v.error());
    }
    auto* r = out->mutable_recipe();
    r->set_name(v->name);
    r->set_version(static_cast<std::uint32_t>(v->version));
    r->set_json(v->json_text);
    r->set_created_unix_ms(v->created_unix_ms);
    if (version) r->set_deleted(!store().get_recipe(req->name()).ok());
    return grpc::Status::OK;
  }

  grpc::Status Put(grpc::ServerContext* ctx, const v1::PutRecipeRequest* req, v1::PutRecipeResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Recipes::service_full_name(), "Put", &caller); !st.ok()) return st;
    controller::FaultError why;
    auto recipe = read_recipe(req->json(), &why);
    if (!recipe.ok()) {
      s_.audit_change(caller, "Recipes.Put", "", "refused: " + why.message());
      return status(why);
    }
    const std::string& name = recipe->name;
    // The version check and the put are one step for this server: two
    // engineers' Puts of one name are serialized here.
    std::lock_guard lock(put_mu_);
    auto latest = store().get_recipe(name);
    const int latest_version = latest.ok() ? latest->version : 0;
    if (req->has_expected_latest_version() && static_cast<int>(req->expected_latest_version()) != latest_version) {
      s_.audit_change(caller, "Recipes.Put", name, "refused: not the expected latest version");
      return api_error(grpc::StatusCode::ABORTED, "expected_latest_version",
                       "the latest version of \"" + name + "\" is " + std::to_string(latest_version) + ", not " +
                           std::to_string(req->expected_latest_version()));
    }
    auto version = store().put_recipe(name, req->json());
    if (!version.ok()) {
      s_.audit_change(caller, "Recipes.Put", name, "failed: " + version.error().message());
      return status(controller::store_write_fault(version.error()));
    }
    out->set_name(name);
    out->set_version(static_cast<std::uint32_t>(*version));
    out->set_created(*version != latest_version);
    s_.audit_change(caller, "Recipes.Put", name + " v" + std::to_string(*version), out->created() ? "stored" : "unchanged");
    return grpc::Status::OK;
  }

  grpc::Status Validate(grpc::ServerContext* ctx, const v1::ValidateRecipeRequest* req, v1::ValidateRecipeResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Recipes::service_full_name(), "Validate", &caller); !st.ok()) return st;
    controller::FaultError why;
    auto recipe = read_recipe(req->json(), &why);
    out->set_valid(recipe.ok());
    if (!recipe.ok())
      *out->mutable_error() = detail(why);
    else
      out->set_normalized_json(controller::recipe_to_json(*recipe).dump(2));
    return grpc::Status::OK;
  }

  grpc::Status Delete(grpc::ServerContext* ctx, const v1::DeleteRecipeRequest* req, v1::DeleteRecipeResponse*) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Recipes::service_full_name(), "Delete", &caller); !st.ok()) return st;
    if (req->name().empty()) return api_error(grpc::StatusCode::INVALID_ARGUMENT, "name", "is required");
    Status st = store().delete_recipe(req->name());
    if (!st.ok()) {
      s_.audit_change(caller, "Recipes.Delete", req->name(), "refused: " + st.error().message());
      if (st.error().code == ErrorCode::kNotFound) return status(fault(Fault::kRecipeNotFound, st.error()));
      return status(st.error());
    }
    s_.audit_change(caller, "Recipes.Delete", req->name(), "deleted");
    return grpc::Status::OK;
  }

 private:
  controller::Store& store() { return s_.controller.store(); }
  Shared& s_;
  std::mutex put_mu_;
};

}  // namespace

std::unique_ptr<grpc::Service> make_recipes_service(Shared& s) { return std::make_unique<RecipesService>(s); }

}  // namespace pmd::api
