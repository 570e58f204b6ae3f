//! JSON Schemas of the `amp.v1` messages in the proto3 JSON mapping, made from the descriptor
//! set the build already has (the one gRPC reflection serves), so the OpenAPI document can
//! never describe a field the protos lack or miss one they gained. Each message and field
//! carries its comment from the `.proto` file.

use std::collections::HashMap;

use prost::Message;
use prost_types::{
    DescriptorProto, EnumDescriptorProto, FieldDescriptorProto, FileDescriptorSet,
    field_descriptor_proto::{Label, Type},
};
use serde_json::{Map, Value, json};

/// The package whose messages are the API's.
const PACKAGE: &str = "amp.v1";

/// Where a message's or enum's schema lives in the document.
pub(super) fn reference(full_name: &str) -> Value {
    json!({"$ref": format!("#/components/schemas/{full_name}")})
}

/// Every message and enum of [`PACKAGE`] (nested ones included), by full name
/// (`amp.v1.PredictRequest`).
pub(super) fn all() -> Map<String, Value> {
    let mut schemas = Map::new();
    let set = match FileDescriptorSet::decode(amp_proto::FILE_DESCRIPTOR_SET) {
        Ok(set) => set,
        Err(error) => {
            // The build's own bytes: only a broken build gets here (a test decodes them).
            tracing::error!(%error, "the compiled-in descriptor set does not decode");
            return schemas;
        }
    };
    for file in set.file.iter().filter(|f| f.package() == PACKAGE) {
        let comments: HashMap<Vec<i32>, String> = file
            .source_code_info
            .iter()
            .flat_map(|info| &info.location)
            .filter_map(|l| Some((l.path.clone(), l.leading_comments.clone()?)))
            .collect();
        let scope = Scope {
            prefix: PACKAGE.to_owned(),
            comments: &comments,
        };
        for (i, message) in file.message_type.iter().enumerate() {
            scope.message(message, vec![4, i as i32], &mut schemas);
        }
        for (i, e) in file.enum_type.iter().enumerate() {
            scope.enumeration(e, vec![5, i as i32], &mut schemas);
        }
    }
    schemas
}

/// Names and comments of one file, under a package or message prefix.
struct Scope<'a> {
    prefix: String,
    comments: &'a HashMap<Vec<i32>, String>,
}

impl Scope<'_> {
    /// The comment at a source path, as a `description`.
    fn describe(&self, path: &[i32], schema: &mut Value) {
        if let Some(text) = self.comments.get(path) {
            let text = text.lines().map(str::trim).collect::<Vec<_>>().join(" ");
            schema["description"] = Value::String(text.trim().to_owned());
        }
    }

    fn message(&self, message: &DescriptorProto, path: Vec<i32>, out: &mut Map<String, Value>) {
        let name = format!("{}.{}", self.prefix, message.name());
        let mut properties = Map::new();
        for (i, field) in message.field.iter().enumerate() {
            let mut schema = field_schema(field);
            self.describe(&[path.as_slice(), &[2, i as i32]].concat(), &mut schema);
            properties.insert(field.json_name().to_owned(), schema);
        }
        let mut schema = json!({"type": "object", "properties": properties});
        self.describe(&path, &mut schema);
        out.insert(name.clone(), schema);
        let nested = Scope {
            prefix: name,
            comments: self.comments,
        };
        for (i, inner) in message.nested_type.iter().enumerate() {
            nested.message(inner, [path.as_slice(), &[3, i as i32]].concat(), out);
        }
        for (i, e) in message.enum_type.iter().enumerate() {
            nested.enumeration(e, [path.as_slice(), &[4, i as i32]].concat(), out);
        }
    }

    fn enumeration(&self, e: &EnumDescriptorProto, path: Vec<i32>, out: &mut Map<String, Value>) {
        let names: Vec<&str> = e.value.iter().map(|v| v.name()).collect();
        let mut schema = json!({"type": "string", "enum": names});
        self.describe(&path, &mut schema);
        out.insert(format!("{}.{}", self.prefix, e.name()), schema);
    }
}

/// One field's value: its scalar's JSON form (64-bit integers as strings or numbers, floats
/// as numbers or `"NaN"` / `"Infinity"` / `"-Infinity"`, enums by name), a reference, or an
/// array of them.
fn field_schema(field: &FieldDescriptorProto) -> Value {
    let single = match field.r#type() {
        Type::Double | Type::Float => json!({"oneOf": [
            {"type": "number"},
            {"type": "string", "enum": ["NaN", "Infinity", "-Infinity"]}
        ]}),
        Type::Int32 | Type::Sint32 | Type::Sfixed32 => {
            json!({"type": "integer", "format": "int32"})
        }
        Type::Uint32 | Type::Fixed32 => {
            json!({"type": "integer", "format": "int32", "minimum": 0})
        }
        Type::Int64 | Type::Sint64 | Type::Sfixed64 | Type::Uint64 | Type::Fixed64 => {
            // Printed as a string (JavaScript's numbers lose precision past 2^53); read
            // either way.
            json!({"oneOf": [
                {"type": "string", "format": "int64", "pattern": "^-?[0-9]+$"},
                {"type": "integer"}
            ]})
        }
        Type::Bool => json!({"type": "boolean"}),
        Type::String => json!({"type": "string"}),
        Type::Bytes => json!({"type": "string", "contentEncoding": "base64"}),
        Type::Message | Type::Enum | Type::Group => {
            reference(field.type_name().trim_start_matches('.'))
        }
    };
    if field.label() == Label::Repeated {
        json!({"type": "array", "items": single})
    } else {
        single
    }
}
