//! `#[derive(Message)]`: one declaration of a reflex sample type.
//!
//! ```ignore
//! /// An IMU reading, once per tick.
//! #[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
//! #[repr(C)]
//! #[message(type_name = "acme::ImuSample")]
//! pub struct ImuSample {
//!     /// Common header.
//!     pub header: SampleHeader,
//!     /// Angular rate about x, y, z, rad/s.
//!     pub gyro: [f64; 3],
//! }
//! ```
//!
//! From it come the iceoryx2 `ZeroCopySend` impl with the stable type name, and the
//! type's [`MessageType`] description, from which `reflex-message` derives the ROS 2
//! schema, the CDR and JSON codecs and the Python class. A struct whose first field is
//! `header` is a stream's sample (`Stamped` and `Message`); any other is a part nested in
//! one (`Pose2`).
//!
//! Checked at compile time: `#[repr(C)]`, named fields, no generics, no padding (every
//! byte is a field, so the layout is the same in every language), every field
//! `ZeroCopySend`, names valid in ROS 2, and `len` naming a `u32` field.
//!
//! Field attributes: `#[message(len = "count_field")]` makes a fixed array a bounded
//! sequence of `count_field` elements; `#[message(time)]` marks a `u64` of nanoseconds,
//! a `builtin_interfaces/Time` in ROS 2; `#[message(rename = "stamp")]` names the field in
//! ROS 2 and JSON.
//!
//! [`MessageType`]: ../reflex_message/struct.MessageType.html
//!
//! `#[derive(Actuation)]` ([`actuation`]) declares a world's command type's controls on
//! its fields.

mod actuation;

use proc_macro::TokenStream;
use proc_macro2::{Span, TokenStream as Tokens};
use quote::quote;
use syn::{Data, DeriveInput, Fields, LitStr, Type, parse_macro_input};

/// Derives a reflex message from a `#[repr(C)]` struct; see the crate docs.
#[proc_macro_derive(Message, attributes(message))]
pub fn derive_message(input: TokenStream) -> TokenStream {
    let input = parse_macro_input!(input as DeriveInput);
    match expand(&input) {
        Ok(t) => t.into(),
        Err(e) => e.to_compile_error().into(),
    }
}

/// Derives `reflex_runtime::actuation::Actuation` from `#[control]` fields; see
/// [`actuation`].
#[proc_macro_derive(Actuation, attributes(control))]
pub fn derive_actuation(input: TokenStream) -> TokenStream {
    let input = parse_macro_input!(input as DeriveInput);
    match actuation::expand(&input) {
        Ok(t) => t.into(),
        Err(e) => e.to_compile_error().into(),
    }
}

struct FieldInfo {
    ident: syn::Ident,
    ty: Type,
    ros_name: String,
    doc: String,
    len: Option<(String, Span)>,
    time: bool,
}

fn docs(attrs: &[syn::Attribute]) -> String {
    let mut lines = Vec::new();
    for a in attrs.iter().filter(|a| a.path().is_ident("doc")) {
        if let syn::Meta::NameValue(nv) = &a.meta {
            if let syn::Expr::Lit(syn::ExprLit {
                lit: syn::Lit::Str(s),
                ..
            }) = &nv.value
            {
                lines.push(s.value().trim().to_string());
            }
        }
    }
    lines.join("\n").trim().to_string()
}

fn has_repr_c(attrs: &[syn::Attribute]) -> bool {
    attrs.iter().filter(|a| a.path().is_ident("repr")).any(|a| {
        let mut c = false;
        let _ = a.parse_nested_meta(|m| {
            c |= m.path.is_ident("C");
            Ok(())
        });
        c
    })
}

/// ROS 2 field names: lowercase, digits and single underscores, starting with a letter
/// and not ending with an underscore (`rosidl_adapter`'s rule).
fn valid_ros_field(name: &str) -> bool {
    let b = name.as_bytes();
    !b.is_empty()
        && b[0].is_ascii_lowercase()
        && b.iter()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || *c == b'_')
        && !name.contains("__")
        && !name.ends_with('_')
}

fn valid_type_name(name: &str) -> Result<(), String> {
    let parts: Vec<&str> = name.split("::").collect();
    let (first, last) = (parts[0], parts[parts.len() - 1]);
    if parts.len() < 2 {
        return Err(format!(
            "type_name {name:?} must be `<crate>::<Name>`, e.g. \"acme::ImuSample\""
        ));
    }
    if !valid_ros_field(first) {
        return Err(format!(
            "type_name {name:?}: the crate part {first:?} must be lowercase snake_case (it becomes the ROS 2 package `{first}_msgs`)"
        ));
    }
    let l = last.as_bytes();
    if l.is_empty() || !l[0].is_ascii_uppercase() || !l.iter().all(u8::is_ascii_alphanumeric) {
        return Err(format!(
            "type_name {name:?}: the name {last:?} must be CamelCase letters and digits (a ROS 2 message name)"
        ));
    }
    Ok(())
}

fn struct_type_name(input: &DeriveInput) -> syn::Result<String> {
    let mut found = None;
    for a in input.attrs.iter().filter(|a| a.path().is_ident("message")) {
        a.parse_nested_meta(|m| {
            if m.path.is_ident("type_name") {
                let s: LitStr = m.value()?.parse()?;
                found = Some((s.value(), s.span()));
                Ok(())
            } else {
                Err(m.error("unknown message attribute; expected `type_name = \"crate::Name\"`"))
            }
        })?;
    }
    let (name, span) = found.ok_or_else(|| {
        syn::Error::new_spanned(
            &input.ident,
            "a message needs its stable type name: #[message(type_name = \"crate::Name\")]",
        )
    })?;
    valid_type_name(&name).map_err(|e| syn::Error::new(span, e))?;
    Ok(name)
}

fn field_info(f: &syn::Field) -> syn::Result<FieldInfo> {
    let ident = f.ident.clone().expect("named fields");
    let mut info = FieldInfo {
        ros_name: ident.to_string(),
        ident,
        ty: f.ty.clone(),
        doc: docs(&f.attrs),
        len: None,
        time: false,
    };
    for a in f.attrs.iter().filter(|a| a.path().is_ident("message")) {
        a.parse_nested_meta(|m| {
            if m.path.is_ident("len") {
                let s: LitStr = m.value()?.parse()?;
                info.len = Some((s.value(), s.span()));
            } else if m.path.is_ident("time") {
                info.time = true;
            } else if m.path.is_ident("rename") {
                let s: LitStr = m.value()?.parse()?;
                info.ros_name = s.value();
            } else {
                return Err(m.error(
                    "unknown field attribute; expected `len = \"count_field\"`, `time` or `rename = \"name\"`",
                ));
            }
            Ok(())
        })?;
    }
    if !valid_ros_field(&info.ros_name) {
        return Err(syn::Error::new_spanned(
            &info.ident,
            format!(
                "field name {:?} is not a valid ROS 2 field name (lowercase letters, digits and single underscores, starting with a letter)",
                info.ros_name
            ),
        ));
    }
    if info.time && !is_ident_type(&info.ty, "u64") {
        return Err(syn::Error::new_spanned(
            &info.ty,
            "#[message(time)] marks a u64 of nanoseconds",
        ));
    }
    if info.len.is_some() && !matches!(info.ty, Type::Array(_)) {
        return Err(syn::Error::new_spanned(
            &info.ty,
            "#[message(len = ...)] applies to a fixed array, the sequence's capacity",
        ));
    }
    Ok(info)
}

fn is_ident_type(ty: &Type, name: &str) -> bool {
    matches!(ty, Type::Path(p) if p.qself.is_none() && p.path.is_ident(name))
}

fn expand(input: &DeriveInput) -> syn::Result<Tokens> {
    let name = &input.ident;
    if !input.generics.params.is_empty() {
        return Err(syn::Error::new_spanned(
            &input.generics,
            "a message type cannot be generic: its layout and type name must be fixed",
        ));
    }
    if !has_repr_c(&input.attrs) {
        return Err(syn::Error::new_spanned(
            name,
            "a message must be #[repr(C)], so that its layout is the same in every process and language",
        ));
    }
    let Data::Struct(data) = &input.data else {
        return Err(syn::Error::new_spanned(name, "a message is a struct"));
    };
    let Fields::Named(named) = &data.fields else {
        return Err(syn::Error::new_spanned(name, "a message has named fields"));
    };
    let type_name = struct_type_name(input)?;
    let doc = docs(&input.attrs);
    let fields: Vec<FieldInfo> = named
        .named
        .iter()
        .map(field_info)
        .collect::<syn::Result<_>>()?;

    let m = quote!(::reflex_message);
    let mut field_exprs = Vec::new();
    for f in &fields {
        let (ident, ty, ros, fdoc) = (&f.ident, &f.ty, &f.ros_name, &f.doc);
        let raw = ident.to_string();
        let count = match &f.len {
            None => quote!(::core::option::Option::None),
            Some((len, span)) => {
                let Some(i) = fields.iter().position(|g| g.ident == *len) else {
                    return Err(syn::Error::new(
                        *span,
                        format!("len = {len:?}: no field of that name in {name}"),
                    ));
                };
                if !is_ident_type(&fields[i].ty, "u32") {
                    return Err(syn::Error::new(
                        *span,
                        format!("len = {len:?}: the count field must be a u32"),
                    ));
                }
                quote!(::core::option::Option::Some(#i))
            }
        };
        let ty_expr = if f.time {
            quote!(#m::FieldType::Time)
        } else {
            quote!(<#ty as #m::Describe>::field_type())
        };
        field_exprs.push(quote! {
            #m::Field {
                name: ::std::string::String::from(#raw),
                ros_name: ::std::string::String::from(#ros),
                offset: ::core::mem::offset_of!(#name, #ident),
                ty: #ty_expr,
                doc: ::std::string::String::from(#fdoc),
                count: #count,
            }
        });
    }
    let idents: Vec<&syn::Ident> = fields.iter().map(|f| &f.ident).collect();
    let types: Vec<&Type> = fields.iter().map(|f| &f.ty).collect();
    let padding_msg = format!(
        "{name} has padding: add explicit `reserved` fields so that every byte belongs to a field"
    );
    let stamped = match fields.first() {
        Some(f) if f.ident == "header" => quote! {
            impl #m::Stamped for #name {
                fn header(&self) -> &#m::SampleHeader { &self.header }
                fn header_mut(&mut self) -> &mut #m::SampleHeader { &mut self.header }
            }
            impl #m::Message for #name {}
        },
        _ => quote!(),
    };
    Ok(quote! {
        // SAFETY: `#[repr(C)]` without padding, every field `ZeroCopySend` (checked below),
        // and the type name is the declared one, which the layout is published under.
        unsafe impl #m::ZeroCopySend for #name {
            unsafe fn type_name() -> &'static str { #type_name }
        }
        const _: () = {
            #[allow(dead_code)]
            fn fields_are_zero_copy_send(s: &#name) {
                #( #m::ZeroCopySend::__is_zero_copy_send(&s.#idents); )*
            }
            assert!(
                ::core::mem::size_of::<#name>() == 0 #( + ::core::mem::size_of::<#types>() )*,
                #padding_msg
            );
        };
        impl #m::Describe for #name {
            fn field_type() -> #m::FieldType {
                #m::FieldType::Message(::std::boxed::Box::new(
                    <Self as #m::Described>::message_type().clone(),
                ))
            }
        }
        // SAFETY: the description is built from the struct's own offsets and field types,
        // all numbers or derived structs (checked by `Describe`), without padding.
        unsafe impl #m::Described for #name {
            fn message_type() -> &'static #m::MessageType {
                static TYPE: ::std::sync::OnceLock<#m::MessageType> = ::std::sync::OnceLock::new();
                TYPE.get_or_init(|| #m::MessageType::from_parts(
                    #type_name,
                    #doc,
                    ::core::mem::size_of::<#name>(),
                    ::core::mem::align_of::<#name>(),
                    ::std::vec![#(#field_exprs),*],
                ))
            }
        }
        #stamped
    })
}
